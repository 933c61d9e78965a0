"""``antx-offboard analyze campaign``: nonlinear closed-loop flights over perturbed plants and wind.

The shell around :mod:`antx_offboard.analysis.campaign`: loads and checks the config, model and
experiments once, builds the cases, runs them on local processes (``--workers``, default
``os.cpu_count()``) or on a Dask distributed cluster (``--scheduler ADDRESS``), shows a rich
progress bar on stderr when it is a terminal, prints the summary (or the JSON) and writes
campaign.json and campaign.md to ``--out``.

Registered as the ``campaign`` sub-command of ``analyze`` (``commands/analyze.py``); the executor
:func:`execute` is what other code (bench/bench_campaign.py) calls.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..errors import UsageError

__all__ = ["add_parser", "execute"]

DEFAULT_EXPERIMENTS = ("doublet_u", "doublet_v", "doublet_w", "yaw_doublet")


def _count(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {v}")
    return v


def _nonneg(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v >= 0.0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be finite and >= 0, got {text}")
    return v


def add_parser(subparsers: Any) -> None:
    """Add ``campaign`` to the ``analyze`` parser's sub-commands."""
    p = subparsers.add_parser(
        "campaign", help="nonlinear closed-loop flights over perturbed plants and wind",
        description="Full nonlinear closed-loop simulations (the daemon's supervisor, laws and "
                    "guard on the emulator's physics, in process, no sockets) of the chosen "
                    "experiments over --samples perturbed plants x --wind-seeds winds; summarizes "
                    "tracking and safety outcomes per experiment. Local processes by default, a "
                    "Dask distributed cluster with --scheduler.")
    p.add_argument("--experiments", metavar="A,B", default=",".join(DEFAULT_EXPERIMENTS),
                   help=f"comma-separated experiment names (default {','.join(DEFAULT_EXPERIMENTS)})")
    p.add_argument("--vehicle", choices=("antx", "sih_quadx"), default="antx",
                   help="physics flown: the model's own (antx, default) or PX4 SIH's quad-X")
    p.add_argument("--model", metavar="PATH", help="model the NDI inverts, and the nominal antx "
                                                   "plant (default configs/models/antx.yaml)")
    p.add_argument("--config", metavar="PATH", help="config file (default configs/default.yaml)")
    p.add_argument("--law", choices=("ndi", "baseline"), default="ndi", help="law flown (ndi)")
    p.add_argument("--samples", type=_count, default=20, help="perturbed plants per experiment (20)")
    p.add_argument("--sigma-scale", type=_nonneg, default=1.0, dest="sigma_scale",
                   help="multiple of the sigmas the plants are drawn with (1; 0 = nominal)")
    p.add_argument("--wind-seeds", type=_count, default=1, dest="wind_seeds",
                   help="wind/noise seeds per plant (1); the wind direction is drawn per seed")
    p.add_argument("--wind", type=_nonneg, default=0.0, metavar="M_S",
                   help="steady wind speed [m/s] (0)")
    p.add_argument("--seed", type=_seed, default=0, help="random seed (0)")
    p.add_argument("--workers", type=_count, default=None,
                   help="local worker processes (default os.cpu_count())")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask distributed scheduler (tcp://HOST:PORT) instead of local processes")
    p.add_argument("--json", action="store_true", help="print the JSON result on stdout")
    p.add_argument("--out", metavar="DIR", help="also write campaign.json and campaign.md here")
    p.set_defaults(func=_run)


# --------------------------------------------------------------------------- executors


def _progress(total: int) -> tuple[Callable[[], None], Callable[[], None]]:
    """(advance, close) of a rich progress bar on stderr, or no-ops when it is not a terminal."""
    if not sys.stderr.isatty():
        return (lambda: None), (lambda: None)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    prog = Progress("flights", BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                    console=Console(stderr=True), transient=True)
    prog.start()
    task = prog.add_task("flights", total=total)
    return (lambda: prog.advance(task)), prog.stop


def _run_local(cases: Sequence[Any], config: Any, model: Any, experiments: Mapping[str, Any],
               workers: int, advance: Callable[[], None]) -> list[dict]:
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from ..analysis.campaign import run_case

    if workers == 1:
        out = []
        for c in cases:
            out.append(run_case(c, config, model, experiments))
            advance()
        return out
    with ProcessPoolExecutor(max_workers=workers) as ex:
        futs = [ex.submit(run_case, c, config, model, experiments) for c in cases]
        for _ in as_completed(futs):
            advance()
        return [f.result() for f in futs]


def check_scheduler(address: str) -> None:
    """One-line UsageError for a malformed or unreachable scheduler address (before a Client)."""
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import backends

    try:
        scheme, loc = parse_address(address, strict=True)
        if scheme not in backends:
            raise ValueError(f"unknown scheme {scheme!r}, known: {', '.join(sorted(backends))}")
        if scheme in ("tcp", "tls"):
            host, port = parse_host_port(loc)
    except (ValueError, TypeError) as exc:
        raise UsageError(f"--scheduler {address!r}: bad address ({exc}); expected tcp://HOST:PORT") from None
    if scheme in ("tcp", "tls"):
        try:
            socket.create_connection((host, port), timeout=5.0).close()
        except OSError as exc:
            raise UsageError(f"--scheduler {address}: cannot connect ({exc.strerror or exc})") from None


def _run_dask(cases: Sequence[Any], config: Any, model: Any, experiments: Mapping[str, Any],
              address: str, advance: Callable[[], None]) -> list[dict]:
    from distributed import Client, as_completed

    from ..analysis.campaign import run_case

    check_scheduler(address)
    try:
        client = Client(address, timeout=10)
    except (OSError, ValueError) as exc:
        raise UsageError(f"--scheduler {address}: {exc}") from None
    try:
        cfg_f, model_f, exps_f = client.scatter([config, model, dict(experiments)],
                                                broadcast=True)
        futs = client.map(run_case, list(cases), config=cfg_f, model=model_f,
                          experiments=exps_f, pure=False)
        for _ in as_completed(futs):
            advance()
        try:
            return list(client.gather(futs))
        except Exception as exc:  # noqa: BLE001 - a worker that cannot run the code
            raise UsageError(f"--scheduler {address}: a worker failed: {type(exc).__name__}: "
                             f"{exc}") from None
    finally:
        client.close()


def execute(cases: Sequence[Any], config: Any, model: Any,
            experiments: Mapping[str, Any] | None = None, *, workers: int | None = None,
            scheduler: str | None = None, progress: bool = True) -> list[dict]:
    """Run :func:`antx_offboard.analysis.campaign.run_case` over ``cases``; results in case order.

    ``scheduler``: a Dask scheduler address (tcp://HOST:PORT); else ``workers`` local processes
    (default ``os.cpu_count()``; 1 runs in this process). ``config``/``model``: the loaded
    objects. ``experiments``: the cases' experiments by name (default: each name the cases carry,
    loaded here by :func:`antx_offboard.files.load_experiment`). ``progress``: a rich bar on
    stderr when it is a terminal.
    """
    if experiments is None:
        from ..files import load_experiment

        experiments = {n: load_experiment(n) for n in dict.fromkeys(c.experiment for c in cases)}
    advance, close = _progress(len(cases)) if progress else ((lambda: None), (lambda: None))
    try:
        if scheduler:
            return _run_dask(cases, config, model, experiments, scheduler, advance)
        return _run_local(cases, config, model, experiments, workers or os.cpu_count() or 1,
                          advance)
    finally:
        close()


# --------------------------------------------------------------------------- the command


def _run(args: argparse.Namespace) -> int:
    from ..analysis.campaign import campaign_cases, summarize, to_markdown
    from ..files import load_config, load_experiment, load_model
    from ..paths import default_model_path

    names = [n.strip() for n in args.experiments.split(",") if n.strip()]
    if not names:
        raise UsageError("--experiments: empty list")
    experiments = {n: load_experiment(n) for n in names}   # ConfigError naming the known ones
    cfg = load_config(args.config)
    model_path = args.model or str(default_model_path())
    model = load_model(model_path)
    if args.scheduler:
        check_scheduler(args.scheduler)
    cases = campaign_cases(names, vehicle=args.vehicle, samples=args.samples,
                           wind_seeds=args.wind_seeds, wind_m_s=args.wind, seed=args.seed,
                           sigma_scale=args.sigma_scale, law=args.law)
    workers = args.workers or os.cpu_count() or 1
    t0 = time.monotonic()
    results = execute(cases, cfg, model, experiments, workers=workers, scheduler=args.scheduler)
    wall = time.monotonic() - t0
    summary = summarize(results)
    setup = {"vehicle": args.vehicle, "model": model.name, "law": args.law,
             "samples": args.samples, "sigma_scale": args.sigma_scale,
             "wind_seeds": args.wind_seeds, "wind_m_s": args.wind, "seed": args.seed}
    report: dict[str, Any] = {"setup": setup, "cases": results, "summary": summary}
    if args.scheduler:
        report["scheduler"] = args.scheduler
    else:
        report["workers"] = workers
    report["wall_s"] = wall
    if args.out:
        out = Path(args.out)
        try:
            out.mkdir(parents=True, exist_ok=True)
            (out / "campaign.json").write_text(json.dumps(report, indent=2))
            (out / "campaign.md").write_text(to_markdown(summary, {
                **setup, "flights": len(results),
                "executor": args.scheduler or f"{workers} local processes",
                "wall_s": f"{wall:.1f}"}))
        except OSError as exc:
            raise UsageError(f"--out {out}: cannot write ({exc.strerror})") from None
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        where = f"on {args.scheduler}" if args.scheduler else f"on {workers} local processes"
        print(f"{len(results)} flights ({args.law} with {model.name} on {args.vehicle}, "
              f"{args.samples} plants x {args.wind_seeds} winds at {args.wind:g} m/s) {where} "
              f"in {wall:.1f} s")
        for exp, s in summary.items():
            tr = next(iter(s["tracking"].values()), None)
            ov = (f"; overshoot p95 {_fmt(tr['overshoot_pct']['p95'])} %" if tr else "")
            print(f"{exp}: {s['fraction_completed']:.0%} completed of {s['runs']} "
                  f"({', '.join(f'{k} {v}' for k, v in s['outcomes'].items())}); worst tilt "
                  f"{_fmt(s['worst_max_tilt_deg'])} deg; loss of control {s['loss_of_control']}"
                  + ov)
        if args.out:
            print(f"report: {Path(args.out) / 'campaign.md'}")
    return 0


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.1f}"
