"""``antx-offboard identify``: grey-box identification from flight logs into a model file.

    antx-offboard identify logs/*_long_sweep.mcap logs/*_lat_sweep.mcap \\
        logs/*_dir_prbs.mcap logs/*_vert_prbs.mcap --out configs/models/mine.yaml
    antx-offboard identify logs/x_long_sweep.mcap --axis long --validate logs/y_long_sweep.mcap
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from ..errors import UsageError

__all__ = ["register"]

AXIS_CHOICES = ("long", "lat", "dir", "vert", "rate", "auto")

#: the rate-loop axis a model-axis experiment excites (long_sweep -> pitch, ...)
_RATE_OF_AXIS = {"longitudinal": "pitch", "lateral": "roll", "directional": "yaw"}


def _band(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        lo, hi = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected FMIN,FMAX in Hz, got {text!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise argparse.ArgumentTypeError(f"need 0 <= FMIN < FMAX, got {text!r}")
    return lo, hi


def _pct(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be a positive percentage, got {text}")
    return v


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v >= 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be >= 0 s, got {text}")
    return v


def _unit_interval(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 <= v < 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {text}")
    return v


def register(sub: Any) -> None:
    p = sub.add_parser(
        "identify", help="identify the model (thesis Tables 1-4) from identification flights",
        description=(
            "Grey-box identification from MCAP flight logs (thesis section 3): frequency-domain "
            "output error for the longitudinal and lateral 3-state models (q, u / p, v), "
            "time-domain output error for directional (r) and vertical (w), first order plus "
            "delay for the rate loop (--axis rate, rates-stage flights). Cramér-Rao sigmas, VAF "
            "and NRMSE; the model file (--out) has the format of configs/models/antx.yaml."))
    p.add_argument("files", nargs="+", metavar="FILE", help="flight logs (.mcap), one per axis")
    p.add_argument("--axis", choices=AXIS_CHOICES, default="auto",
                   help="axis to identify (default auto: every axis each log excited)")
    p.add_argument("--validate", action="append", default=[], metavar="FILE",
                   help="validation flight of the same experiment (repeatable): VAF/NRMSE of "
                        "the identified model on it")
    p.add_argument("--band", type=_band, metavar="FMIN,FMAX",
                   help="frequency band [Hz] of the long/lat fit (default: the experiment's "
                        "sweep band, else the excited band of the input)")
    p.add_argument("--model", type=Path, metavar="START.yaml",
                   help="starting values, and the axes not identified here "
                        "(default configs/models/antx.yaml)")
    p.add_argument("--out", type=Path, metavar="MODEL.yaml", help="write the identified model")
    p.add_argument("--report", type=Path, metavar="DIR",
                   help="write PNG plots and a Markdown summary into DIR")
    p.add_argument("--json", action="store_true", help="print JSON instead of the tables")
    g = p.add_argument_group("estimation options")
    g.add_argument("--sigma-threshold", type=_pct, default=50.0, metavar="PCT",
                   help="flag parameters whose sigma %% exceeds PCT (default 50; the thesis "
                        "dropped Y_p at 90 %%)")
    g.add_argument("--fix-flagged", action="store_true",
                   help="fix flagged parameters at zero and re-estimate (never the control "
                        "derivatives)")
    g.add_argument("--coherence", type=_unit_interval, default=0.6, metavar="MIN",
                   help="squared coherence below which a frequency is not used (default 0.6)")
    g.add_argument("--skip", type=_seconds, default=0.0, metavar="S",
                   help="seconds dropped at the start of each excitation window (transients "
                        "of the take-off or settle; default 0)")
    g.add_argument("--no-delay", action="store_true", help="no equivalent time delay")
    g.add_argument("--no-lag", action="store_true",
                   help="no actuator lag in the model input (the thesis structures as printed)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from .. import __version__
    from ..files import load_model, save_model
    from ..flightlog.ident_data import read_ident_data
    from ..flightlog.ident_report import format_tables, result_json, write_report
    from ..ident import AXIS_ALIASES, identify_axis, to_model, validate_axis
    from ..model.params import model_to_dict
    from ..paths import default_model_path

    start_path = args.model or default_model_path()
    start = load_model(start_path)
    rate = args.axis == "rate"
    want = None if args.axis in ("auto", "rate") else [AXIS_ALIASES[args.axis]]
    if args.out is not None and args.out.suffix not in (".yaml", ".yml"):
        raise UsageError(f"--out {args.out}: expected a .yaml model file")

    datasets: dict[str, Any] = {}
    logs: dict[str, str] = {}
    rate_sets: dict[str, tuple[bool, Any, str]] = {}   # rate axis -> (its log excited it, data, log)
    rate_gains: dict[str, float] = {}     # the vehicle's MC_*RATE_* in the logs the rate loop came from
    for f in args.files:
        d = read_ident_data(f, axes=want, rate=rate, skip_s=args.skip)
        if rate or d.output_stage == "rates":
            rate_gains.update({k: v for k, v in d.vehicle_params.items()
                               if k.startswith(("MC_ROLLRATE_", "MC_PITCHRATE_", "MC_YAWRATE_"))
                               and k.rsplit("_", 1)[-1] in ("P", "I", "D", "K")})
        if not d.data:
            raise UsageError(f"{f}: nothing to identify")
        if rate:
            # one rate axis per log where several logs have it: the log that excited it
            excited_rate = {_RATE_OF_AXIS[a] for a in d.excited if a in _RATE_OF_AXIS}
            for ax, data in d.data.items():
                own = ax in excited_rate
                if ax not in rate_sets or (own and not rate_sets[ax][0]):
                    rate_sets[ax] = (own, data, str(f))
            continue
        for ax, data in d.data.items():
            if ax in datasets:
                raise UsageError(f"{f}: the {ax} axis is also in {logs[ax]}: give one log per "
                                 "axis (use the other with --validate)")
            datasets[ax] = data
            logs[ax] = str(f)
        if args.axis == "auto" and d.output_stage == "rates":
            # a rates-stage flight also measured PX4's closed rate loop (rate setpoint -> rate):
            # the rate_loop block comes from it, never from the start model (another vehicle)
            r = read_ident_data(f, axes=None, rate=True, skip_s=args.skip)
            excited_rate = {_RATE_OF_AXIS[a] for a in d.excited if a in _RATE_OF_AXIS}
            for ax, data in r.data.items():
                own = ax in excited_rate
                if ax not in rate_sets or (own and not rate_sets[ax][0]):
                    rate_sets[ax] = (own, data, str(f))
    for ax, (_own, data, f) in rate_sets.items():
        datasets[ax] = data
        logs[ax] = f
    results = {}
    for ax, data in datasets.items():
        results[ax] = identify_axis(
            data, start, band_hz=args.band, delay=not args.no_delay,
            actuator_lag=not args.no_lag, coherence_min=args.coherence,
            sigma_threshold_pct=args.sigma_threshold, fix_flagged=args.fix_flagged)
    validation: dict[str, dict[str, Any]] = {}
    val_logs: dict[str, str] = {}
    for f in args.validate:
        d = read_ident_data(f, axes=None, rate=rate, skip_s=args.skip)
        hit = [ax for ax in d.data if ax in results]
        if not hit:
            raise UsageError(f"--validate {f}: it excited {', '.join(d.data) or 'nothing'}, "
                             f"none of the identified axes ({', '.join(results)})")
        for ax in hit:
            validation[ax] = validate_axis(results[ax], d.data[ax], start,
                                           coherence_min=args.coherence)
            val_logs[ax] = str(f)

    model_file = None
    if args.out is not None:
        meta = _provenance(results, validation, logs, val_logs, str(start_path), __version__,
                           args)
        model = to_model(start, list(results.values()), name=args.out.stem,
                         source="antx-offboard identify "
                                + " ".join(Path(f).name for f in args.files),
                         meta=meta)
        if rate_sets and rate_gains and model.rate_loop is not None:
            # the rate loop was identified with the vehicle's own rate-loop gains
            gains = {k: float(f"{v:.6g}") for k, v in sorted(rate_gains.items())}   # float32 on the wire
            model = replace(model, rate_loop=replace(model.rate_loop, gains=gains))
        try:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            save_model(model, args.out)
        except OSError as exc:
            raise UsageError(f"--out {args.out}: cannot write ({exc.strerror})") from None
        loaded = load_model(args.out)  # the file must load unchanged
        if model_to_dict(loaded) != model_to_dict(model):
            raise UsageError(f"--out {args.out}: written model does not load back unchanged")
        model_file = str(args.out)
    report_files: list[str] = []
    if args.report is not None:
        report_files = [str(x) for x in write_report(args.report, results, validation, logs,
                                                      val_logs, model_file)]
    if args.json:
        out = result_json(results, validation, model_file)
        if report_files:
            out["report_files"] = report_files
        print(json.dumps(out, indent=2))
    else:
        sys.stdout.write(format_tables(results, validation, logs, val_logs))
        if model_file:
            print(f"model written: {model_file}")
        for r in report_files:
            print(r)
    return 0


def _provenance(results: dict[str, Any], validation: dict[str, Any], logs: dict[str, str],
                val_logs: dict[str, str], start_path: str, version: str,
                args: argparse.Namespace) -> dict[str, Any]:
    from ..flightlog.ident_report import fit_dict

    axes: dict[str, Any] = {}
    for ax, r in results.items():
        a: dict[str, Any] = {
            "log": logs[ax], "method": r.method, "outputs": list(r.outputs),
            "band_hz": [round(float(x), 6) for x in r.band_hz] if r.band_hz else None,
            "samples": int(r.n_samples), "duration_s": round(float(r.duration_s), 3),
            "fit": fit_dict(r.fit),
        }
        extra = {k: {"value": float(e.value), "unit": e.unit,
                     "sigma_pct": _finite(e.sigma_pct)} for k, e in r.extra.items()
                 if k in ("delay_s", "tau_act_s")}
        if extra:
            a["input_dynamics"] = extra
        flagged = r.flagged
        if flagged:
            a["flagged"] = flagged
        fixed = [k for k, e in r.parameters.items() if e.fixed]
        if fixed:
            a["fixed"] = fixed
        if ax in validation:
            a["validation"] = {"log": val_logs[ax], "fit": fit_dict(validation[ax])}
        axes[ax] = a
    return {"identification": {
        "tool": f"antx-offboard {version} identify",
        "logs": sorted(set(logs.values())),
        "start_model": start_path,
        "sigma_threshold_pct": float(args.sigma_threshold),
        "coherence_min": float(args.coherence),
        "skip_s": float(args.skip),
        "axes": axes,
    }}


def _finite(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None
