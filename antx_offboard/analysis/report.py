"""The whole analysis as one pure function and its JSON / Markdown renderings."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..config import ControllerConfig
from ..model import Model
from .linear import Nominal, analyze_nominal
from .montecarlo import MonteCarloResult, OpenLoopUncertainty, inverted_open_loop, monte_carlo
from .mu import MuResult, loop_mu

__all__ = ["Analysis", "analyze", "to_json", "to_markdown"]


@dataclass(frozen=True)
class Analysis:
    model: Model
    plant: Model
    output: str
    rates_stage: str
    law: str
    rate_hz: float
    nominal: Nominal
    monte_carlo: MonteCarloResult
    open_loop: OpenLoopUncertainty
    mu: MuResult
    has_sigmas: bool
    notes: tuple[str, ...]

    @property
    def weakest_channel(self) -> str:
        return self.nominal.weakest_channel


def analyze(
    model: Model,
    config: ControllerConfig,
    plant: Model | None = None,
    output: str | None = None,
    samples: int = 1000,
    seed: int = 0,
    omega: np.ndarray | None = None,
    rates_stage: str | None = None,
) -> Analysis:
    """Items 1-5 of the analysis. Pure. A model without sigmas or an unstable nominal loop is a
    result (``notes`` say it), not an error."""
    pl = plant or model
    law = getattr(config, "law", "ndi")
    stage = "rates" if law == "baseline" else (output or config.output)
    rstage = rates_stage or getattr(config, "rates_stage", "ideal")
    hz = float(config.rate_hz)
    nom, _ = analyze_nominal(model, config, pl, stage, hz, rates_stage=rates_stage)
    has_sigmas = any(p.sigma > 0 for a in ("longitudinal", "lateral", "directional", "vertical")
                     for p in pl.axis(a).params.values())
    mc = monte_carlo(model, config, pl, stage, hz, samples if has_sigmas else min(samples, 1),
                     seed, rates_stage=rates_stage)
    ol = inverted_open_loop(model, pl, samples=min(samples, 1000), seed=seed)
    mu = loop_mu(model, config, pl, stage, hz, omega=omega, rates_stage=rates_stage)
    notes = list(nom.notes)
    if not nom.stable:
        notes.append(f"the nominal closed loop is UNSTABLE (spectral radius "
                     f"{nom.spectral_radius:.4f}, channel {', '.join(nom.unstable_channels) or '?'})"
                     f": these gains must not fly this plant")
    if not has_sigmas:
        notes.append(f"the plant model {pl.name!r} has no sigmas: Monte Carlo, nu-gap and mu "
                     f"have nothing to vary (nominal analysis only)")
    if not mu.available:
        notes.append(f"mu: {mu.reason}")
    if stage == "rates" and pl.rate_loop is not None:
        notes.append("rate_loop delays are drawn in the Monte Carlo but are not in mu's Delta")
    return Analysis(model, pl, stage, rstage if stage == "rates" else "", law, hz, nom, mc, ol, mu,
                    has_sigmas, tuple(notes))


def _f(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def to_json(a: Analysis) -> dict[str, Any]:
    """The report; keys of the issue (nominal, monte_carlo, nu_gap, mu, weakest_channel) plus
    context (setup, open_loop, notes)."""
    nom, mc, mu = a.nominal, a.monte_carlo, a.mu
    poles = [[float(p.real), float(p.imag)] for p in nom.poles]
    fin_pm = {c: v[np.isfinite(v)] for c, v in mc.phase_margin_deg.items()}
    return {
        "setup": {"model": a.model.name, "plant": a.plant.name, "output": a.output,
                  "rates_stage": a.rates_stage, "law": a.law, "rate_hz": a.rate_hz,
                  "rate_loop": nom.rate_loop_source, "seed": mc.seed},
        "nominal": {
            "stable": nom.stable,
            "poles": poles,
            "spectral_radius": nom.spectral_radius,
            "worst_damping": nom.worst_damping,
            "margins": {c: m.as_dict() for c, m in nom.margins.items()},
        },
        "monte_carlo": {
            "samples": mc.samples,
            "fraction_stable": mc.fraction_stable,
            "worst_damping": _f(float(np.min(mc.worst_damping))) if mc.samples else None,
            "disk_margin_min": {c: _f(float(np.min(v))) for c, v in mc.disk_margin.items()} if mc.samples else {},
            "disk_margin_p05": {c: _f(float(np.percentile(v, 5))) for c, v in mc.disk_margin.items()} if mc.samples else {},
            "phase_margin_deg_min": {c: _f(float(np.min(v))) if v.size else None for c, v in fin_pm.items()},
        },
        "nu_gap": {
            "max": _f(float(np.max(mc.nu_gap))) if mc.samples else None,
            "median": _f(float(np.median(mc.nu_gap))) if mc.samples else None,
            "b_pc": _f(mc.b_pc),
            "fraction_guaranteed": mc.fraction_guaranteed,
        },
        "mu": {
            "peak_upper": _f(mu.peak_upper),
            "peak_lower": _f(mu.peak_lower),
            "peak_freq_rad_s": _f(mu.peak_freq_rad_s),
            "robust": mu.robust,
            "sigma_scale_limit": _f(mu.sigma_scale_limit),
            "per_axis_peak_upper": {k: _f(v) for k, v in mu.per_axis.items()},
            "parameters": list(mu.params),
            "available": mu.available,
        },
        "open_loop": {"nominal_pole": a.open_loop.nominal, "one_sigma_pole": a.open_loop.one_sigma,
                      "spread": a.open_loop.spread},
        "weakest_channel": a.weakest_channel,
        "notes": list(a.notes),
    }


def to_markdown(a: Analysis, figures: list[str] | None = None) -> str:
    j = to_json(a)
    nom, mc, mu = a.nominal, a.monte_carlo, a.mu
    st = j["setup"]
    stage = st["output"] + (f" ({st['rates_stage']})" if st["rates_stage"] else "")
    lines = [f"# Robust stability: controller on `{st['model']}`, vehicle `{st['plant']}`", "",
             f"Law {st['law']}, {stage} stage at {st['rate_hz']:g} Hz; rate loop: {st['rate_loop']}.",
             ""]
    verdict = "STABLE" if nom.stable else "UNSTABLE"
    lines += [(f"**Nominal loop: {verdict}** (spectral radius {nom.spectral_radius:.4f}, worst "
              f"damping {nom.worst_damping:.2f}). **Weakest channel: {a.weakest_channel}.**"), ""]
    lines += [("| channel | disk margin | disk GM | disk PM [deg] | GM [dB] | PM [deg] | "
              "delay margin [ms] | crossover [rad/s] |"), "|---|---|---|---|---|---|---|---|"]
    for c, m in nom.margins.items():
        lines.append(f"| {c} | {m.disk_margin:.2f} | {m.disk_gain_margin:.2f} | "
                     f"{m.disk_phase_margin_deg:.0f} | {m.gain_margin_db:.1f} | "
                     f"{m.phase_margin_deg:.1f} | {m.delay_margin_s * 1e3:.0f} | "
                     f"{m.w_gain_cross_rad_s:.1f} |")
    lines.append("")
    if a.has_sigmas:
        n = j["nu_gap"]
        lines += [(f"Monte Carlo ({mc.samples} plants, seed {mc.seed}): **{mc.fraction_stable:.1%} "
                  f"stable**, worst damping {j['monte_carlo']['worst_damping']}."), "",
                  (f"nu-gap: max {n['max']:.4f}, median {n['median']:.4f} vs b(P, C) = "
                  f"{n['b_pc']:.4f}: {n['fraction_guaranteed']:.1%} of the draws guaranteed "
                  f"stable by the gap."), ""]
    if mu.available:
        lines += [f"mu over the sigma box: peak upper {mu.peak_upper:.4f}, lower "
                  f"{mu.peak_lower:.4f} at {mu.peak_freq_rad_s:.2f} rad/s -> "
                  f"{'robustly stable' if mu.robust else 'NOT robustly stable'}; the sigmas may "
                  f"grow {mu.sigma_scale_limit:.1f}x. Per axis: "
                  + ", ".join(f"{k} {v:.3f}" for k, v in mu.per_axis.items()) + ".", ""]
    ol = a.open_loop.spread
    if ol:
        lines += ["Inverted open loop (thesis 5.1, ideally an integrator): pole spread (1 sigma) "
                  + ", ".join(f"{k} {v['std']:.3f} 1/s" for k, v in ol.items()) + ".", ""]
    for note in a.notes:
        lines.append(f"- {note}")
    if figures:
        lines += [""] + [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"
