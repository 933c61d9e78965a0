"""``antx-offboard analyze``: robust stability of the loop (thesis section 5) as a report.

``antx-offboard analyze campaign ...``: nonlinear closed-loop campaigns (analyze_campaign.py).

The shell: reads the model/plant/config files, runs ``analysis.analyze`` (pure), writes
report.json, report.md and PNG figures to ``--out``, prints the summary (or the JSON).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import UsageError

__all__ = ["register"]


def _pos_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {v}")
    return v


def _freq(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected FMIN,FMAX in rad/s, got {text!r}") from None
    if not (0 < lo < hi and math.isfinite(hi)):
        raise argparse.ArgumentTypeError(f"need 0 < FMIN < FMAX, got {text!r}")
    return lo, hi


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "analyze", help="robust stability of the loop: margins, Monte Carlo, nu-gap, mu",
        description="Linear analysis of the controller (the code and gains that fly) inverting "
                    "--model and flying --plant: nominal poles and loop-at-a-time margins, Monte "
                    "Carlo over the plant's sigmas, nu-gap vs b(P,C), mu over the sigma box. "
                    "Writes report.json, report.md and PNG figures to --out.")
    p.add_argument("--model", metavar="PATH", help="model the controller inverts "
                                                   "(default: configs/models/antx.yaml)")
    p.add_argument("--plant", metavar="PATH", help="model of the vehicle flown (default: --model)")
    p.add_argument("--config", metavar="PATH", help="config file (controller section; default "
                                                    "configs/default.yaml)")
    p.add_argument("--output", choices=("rates", "torque"), help="output stage (default: config)")
    p.add_argument("--rates-stage", choices=("inversion", "ideal"), dest="rates_stage",
                   help="rates stage of the NDI (default: config controller.rates_stage)")
    p.add_argument("--samples", type=_pos_int, default=1000, help="Monte Carlo draws (1000)")
    p.add_argument("--seed", type=_pos_int, default=0, help="random seed (0)")
    p.add_argument("--freq", type=_freq, metavar="FMIN,FMAX",
                   help="mu frequency range [rad/s] (default 0.01 to Nyquist)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: analysis/<model>_on_"
                                                "<plant>_<stage>)")
    p.add_argument("--json", action="store_true", help="print the JSON report on stdout")
    p.add_argument("--no-plots", action="store_true", dest="no_plots", help="skip the PNG figures")
    p.set_defaults(func=_run)
    # `analyze campaign ...`: an optional sub-command; without it `analyze [options]` is the
    # linear analysis above, unchanged (the sub-command's func overrides _run when present)
    from . import analyze_campaign

    sub = p.add_subparsers(dest="analyze_command", metavar="campaign", title="sub-commands")
    analyze_campaign.add_parser(sub)


def _run(args: argparse.Namespace) -> int:
    from ..analysis.report import analyze, to_json, to_markdown
    from ..files import load_config, load_model
    from ..paths import default_model_path

    cfg = load_config(args.config)
    ctrl = cfg.controller
    model = load_model(args.model or default_model_path())
    plant = load_model(args.plant) if args.plant else model
    omega = None
    if args.freq:
        nyq = math.pi * ctrl.rate_hz
        if args.freq[0] >= nyq:
            raise UsageError(f"--freq: FMIN {args.freq[0]} rad/s is above Nyquist ({nyq:.0f} rad/s)")
        omega = np.logspace(math.log10(args.freq[0]), math.log10(min(args.freq[1], nyq * 0.999)), 150)
    if args.rates_stage:
        ctrl = dataclasses.replace(ctrl, rates_stage=args.rates_stage)
    a = analyze(model, ctrl, plant, args.output, args.samples, args.seed, omega, args.rates_stage)
    stage = a.output + (f"-{a.rates_stage}" if a.rates_stage else "")
    out = Path(args.out) if args.out else Path("analysis") / f"{model.name}_on_{plant.name}_{stage}"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot create ({exc.strerror})") from None
    figs = [] if args.no_plots else _plots(a, out)
    report = to_json(a)
    (out / "report.json").write_text(json.dumps(report, indent=2))
    (out / "report.md").write_text(to_markdown(a, figs))
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        _summary(report, out)
    return 0


def _summary(r: dict, out: Path) -> None:
    n, mc, nu, mu = r["nominal"], r["monte_carlo"], r["nu_gap"], r["mu"]
    s = r["setup"]
    print(f"controller on {s['model']}, vehicle {s['plant']}, {s['law']} {s['output']}"
          + (f" ({s['rates_stage']})" if s["rates_stage"] else "") + f" at {s['rate_hz']:g} Hz")
    ch = r["weakest_channel"]
    m = n["margins"].get(ch, {})
    if n["stable"]:
        print(f"nominal: stable; weakest channel {ch}: disk margin {m.get('disk_margin', 0):.2f}, "
              f"phase margin {_fmt(m.get('phase_margin_deg'))} deg, gain margin "
              f"{_fmt(m.get('gain_margin_db'))} dB")
    else:
        print(f"nominal: UNSTABLE (spectral radius {n['spectral_radius']:.4f}); channel {ch}")
    if mc["samples"] > 1:
        print(f"monte carlo: {mc['fraction_stable']:.1%} of {mc['samples']} stable, worst "
              f"damping {_fmt(mc['worst_damping'], 3)}")
        print(f"nu-gap: max {_fmt(nu['max'], 4)} vs b(P,C) {_fmt(nu['b_pc'], 4)}; "
              f"{nu['fraction_guaranteed']:.1%} guaranteed")
    if mu["available"]:
        print(f"mu: peak {mu['peak_upper']:.4f} (lower {mu['peak_lower']:.4f}) at "
              f"{mu['peak_freq_rad_s']:.2f} rad/s; {'robust' if mu['robust'] else 'NOT robust'}, "
              f"sigmas x{mu['sigma_scale_limit']:.1f}")
    for note in r["notes"]:
        print(f"note: {note}")
    print(f"report: {out / 'report.md'}")


def _fmt(v: float | None, nd: int = 1) -> str:
    return "n/a" if v is None else f"{v:.{nd}f}"


def _plots(a: Any, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    mu, mc = a.mu, a.monte_carlo
    if mu.available:
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.semilogx(mu.omega, mu.upper, label="upper bound (AB13MD at the peaks)")
        pos = mu.lower > 1e-3 * max(mu.peak_upper, 1e-300)
        ax.semilogx(mu.omega[pos], mu.lower[pos], "o", ms=3, label="lower bound")
        ax.set_xlabel("frequency [rad/s]"); ax.set_ylabel("mu"); ax.grid(True, which="both")
        ax.set_title(f"mu over the sigma box: peak {mu.peak_upper:.3f} at {mu.peak_freq_rad_s:.2f} rad/s")
        ax.legend(); fig.tight_layout(); fig.savefig(out / "mu.png", dpi=110); plt.close(fig)
        files.append("mu.png")
    if mc.samples:
        s = np.log(mc.poles[np.abs(mc.poles) > 1e-9].astype(complex)) / mc.dt
        s0 = np.log(mc.nominal_poles[np.abs(mc.nominal_poles) > 1e-9].astype(complex)) / mc.dt
        fig, ax = plt.subplots(figsize=(7, 5))
        keep = np.abs(s) < 80
        ax.plot(s.real[keep], s.imag[keep], ".", ms=1, alpha=0.3, label="Monte Carlo")
        k0 = np.abs(s0) < 80
        ax.plot(s0.real[k0], s0.imag[k0], "rx", label="nominal")
        ax.axvline(0, color="k", lw=0.8); ax.grid(True)
        ax.set_xlabel("Re s [1/s]"); ax.set_ylabel("Im s [rad/s]")
        ax.set_title(f"closed-loop poles (|s| < 80), {mc.fraction_stable:.1%} stable")
        ax.legend(); fig.tight_layout(); fig.savefig(out / "poles.png", dpi=110); plt.close(fig)
        files.append("poles.png")
        fig, axs = plt.subplots(2, 3, figsize=(10, 5.5))
        for axx, (c, v) in zip(axs.ravel(), mc.disk_margin.items()):
            axx.hist(v[mc.stable], bins=30)
            axx.axvline(a.nominal.margins[c].disk_margin, color="r")
            axx.set_title(f"{c}: disk margin")
        fig.tight_layout(); fig.savefig(out / "margins.png", dpi=110); plt.close(fig)
        files.append("margins.png")
        if mc.steps:
            fig, axs = plt.subplots(2, 2, figsize=(10, 6))
            for axx, (c, (t, lo, hi, nom)) in zip(axs.ravel(), mc.steps.items()):
                axx.fill_between(t, lo, hi, alpha=0.3, label="envelope")
                axx.plot(t, nom, "k", lw=1, label="nominal")
                axx.set_title(f"{c} step response"); axx.set_xlabel("t [s]"); axx.grid(True)
            axs[0, 0].legend(); fig.tight_layout(); fig.savefig(out / "steps.png", dpi=110)
            plt.close(fig)
            files.append("steps.png")
    return files


if __name__ == "__main__":  # pragma: no cover
    sys.exit(0)
