"""Campaigns of full nonlinear closed-loop flights over perturbed plants and wind (issue 11, item 7).

Where the linear analysis (``monte_carlo``, ``loop_mu``) asks whether the loop is stable, a
campaign flies it: the daemon's supervisor, laws and guard on the emulator's physics
(:func:`antx_offboard.supervisor.inprocess.fly_in_process`, no sockets), for every chosen
experiment x N perturbed plants x K wind seeds, and summarizes tracking and safety outcomes.

- :func:`campaign_cases` builds the list of cases, reproducible by seed;
- :func:`run_case` flies one case and returns a plain dict (picklable in and out: the unit of
  work an executor ships to a local process or a Dask worker);
- :func:`summarize` reduces the results per experiment.

The executors (local processes, a Dask cluster) live in the shell
(``antx_offboard.commands.analyze_campaign``), and so does the reading of the config, model and
experiment files: pure, no clock, no I/O.

Randomness: case ``sample`` i draws its plant from ``numpy.random.default_rng(mismatch_seed)``
(``Model.perturbed`` for the ``antx`` truth, ``QuadXParams.perturbed`` for the ``sih_quadx``
physics), scaled by ``sigma_scale``; wind seed j fixes the wind direction (uniform over 360 deg),
the sensor noise and the gusts (``fly_in_process(seed=...)``). The same N plants and K winds are
used for every experiment (common random numbers: experiments compare on the same draws).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..config import Config
from ..experiments import Experiment
from ..model import Model

__all__ = ["VEHICLES", "CampaignCase", "campaign_cases", "run_case", "summarize"]

VEHICLES = ("antx", "sih_quadx")

#: supervisor event kinds that are bookkeeping, not safety (kept in the results, not counted)
ROUTINE_EVENTS = frozenset({"takeover", "flight_over"})

#: tracking figures summarized, and the percentiles reported of each
TRACKING_FIELDS = ("rms_error", "overshoot_pct", "rise_time_s")
PERCENTILES = (50, 95)


@dataclass(frozen=True)
class CampaignCase:
    """One closed-loop flight of a campaign.

    ``index``: position in the campaign (results are ordered by it); ``sample``: perturbed-plant
    index, ``mismatch_seed`` the seed of its draw and ``sigma_scale`` the multiple of the sigmas
    (0: the nominal plant); ``wind_seed``: seed of the noise, gusts and direction;
    ``wind_m_s`` [m/s] steady wind from ``wind_from_deg`` [deg, 0 = from north].
    """

    index: int
    experiment: str
    vehicle: str
    sample: int
    mismatch_seed: int
    sigma_scale: float
    wind_seed: int
    wind_m_s: float
    wind_from_deg: float
    law: str = "ndi"


def campaign_cases(experiments: Sequence[str], *, vehicle: str = "antx", samples: int = 10,
                   wind_seeds: int = 1, wind_m_s: float = 0.0, seed: int = 0,
                   sigma_scale: float = 1.0, law: str = "ndi") -> list[CampaignCase]:
    """Cases for ``experiments`` x ``samples`` perturbed plants x ``wind_seeds`` winds.

    Parameters
    ----------
    experiments : experiment names (catalogue names or paths, as ``load_experiment`` takes them).
    vehicle : ``antx`` (the identified model as the plant) or ``sih_quadx`` (PX4 SIH's physics).
    samples, wind_seeds : number of plant draws and of wind/noise seeds (>= 1 each).
    wind_m_s : steady wind speed [m/s] of every case; its direction is drawn per wind seed.
    seed : master seed: the same seed gives the same cases.
    sigma_scale : multiple of the sigmas the plants are drawn with (0: every plant nominal).

    Returns
    -------
    list of CampaignCase, ordered experiment-major, then sample, then wind seed.
    """
    if vehicle not in VEHICLES:
        raise ValueError(f"vehicle must be one of {', '.join(VEHICLES)}, got {vehicle!r}")
    if samples < 1 or wind_seeds < 1:
        raise ValueError(f"samples and wind_seeds must be >= 1, got {samples}, {wind_seeds}")
    if not experiments:
        raise ValueError("no experiments")
    if not (wind_m_s >= 0.0 and math.isfinite(wind_m_s)) or not (sigma_scale >= 0.0
                                                               and math.isfinite(sigma_scale)):
        raise ValueError(f"wind_m_s and sigma_scale must be finite and >= 0, got {wind_m_s}, "
                         f"{sigma_scale}")
    rng = np.random.default_rng(seed)
    plant_seeds = [int(s) for s in rng.integers(0, 2**31 - 1, size=samples)]
    wind = [(int(s), float(d)) for s, d in zip(rng.integers(1, 2**31 - 2, size=wind_seeds),
                                               rng.uniform(0.0, 360.0, size=wind_seeds))]
    cases = []
    for exp in experiments:
        for i, ps in enumerate(plant_seeds):
            for ws, wd in wind:
                cases.append(CampaignCase(len(cases), str(exp), vehicle, i, ps, float(sigma_scale),
                                          ws, float(wind_m_s), wd if wind_m_s > 0 else 0.0, law))
    return cases


def _num(v: Any) -> float | None:
    """Plain float for JSON; NaN/inf (an undefined figure) -> None."""
    if v is None:
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def run_case(case: CampaignCase, config: Config, model: Model,
             experiments: Mapping[str, Experiment]) -> dict[str, Any]:
    """Fly ``case`` in process and return its figures as a plain (JSON-able) dict.

    ``config``/``model``: loaded and checked once by the shell. ``model`` is the model the NDI
    inverts and, on ``antx``, the nominal plant the case's perturbed truth is drawn from.
    ``experiments``: the loaded experiments by the names the cases carry (``case.experiment``).

    Returns ``{index, experiment, vehicle, sample, wind_seed, wind_m_s, wind_from_deg, outcome,
    completed, trip, t_takeover_s, t_trip_s, max_tilt_deg, max_tilt_after_trip_deg, tracking:
    {axis: {rms_error, overshoot_pct, rise_time_s}}, events: [kind, ...], guard_peaks}``
    (times [s], tilts [deg]; an undefined figure is None). A flight that raises is a result, not
    a crash: ``outcome`` "error" and ``error`` the message.
    """
    from ..sim import QuadXParams
    from ..supervisor.inprocess import fly_in_process

    base = {"index": case.index, "experiment": case.experiment, "vehicle": case.vehicle,
            "sample": case.sample, "wind_seed": case.wind_seed, "wind_m_s": case.wind_m_s,
            "wind_from_deg": case.wind_from_deg}
    rng = np.random.default_rng(case.mismatch_seed)
    truth = quadx = None
    if case.vehicle == "antx":
        truth = model.perturbed(rng, case.sigma_scale)
    else:
        quadx = QuadXParams().perturbed(rng, case.sigma_scale)
    try:
        if case.experiment not in experiments:
            raise ValueError(f"experiment {case.experiment!r} not given (given: "
                           f"{', '.join(sorted(experiments)) or 'none'})")
        r = fly_in_process(config, model, experiments[case.experiment], vehicle=case.vehicle,
                           truth=truth, quadx=quadx, law=case.law, seed=case.wind_seed,
                           wind_m_s=case.wind_m_s, wind_from_deg=case.wind_from_deg)
    except Exception as exc:  # noqa: BLE001 - one bad draw must not lose the campaign
        return {**base, "outcome": "error", "completed": False, "trip": False,
                "t_takeover_s": None, "t_trip_s": None, "max_tilt_deg": None,
                "max_tilt_after_trip_deg": None, "tracking": {}, "events": [], "guard_peaks": {},
                "error": f"{type(exc).__name__}: {exc}"}
    return {**base, "outcome": str(r.outcome.value), "completed": r.outcome.value == "completed",
            "trip": r.t_trip_s is not None, "t_takeover_s": _num(r.t_takeover_s),
            "t_trip_s": _num(r.t_trip_s), "max_tilt_deg": _num(r.max_tilt_deg),
            "max_tilt_after_trip_deg": _num(r.max_tilt_after_trip_deg),
            "tracking": {ax: {k: _num(m.get(k)) for k in TRACKING_FIELDS}
                         for ax, m in r.tracking.items()},
            "events": [str(e.kind) for e in r.events],
            "guard_peaks": {k: _num(v) for k, v in r.guard_peaks.items()}}


def _stats(values: list[float]) -> dict[str, float | None]:
    """p50/p95/max of the defined values (None when there are none)."""
    if not values:
        return {**{f"p{p}": None for p in PERCENTILES}, "max": None}
    xs = np.sort(np.asarray(values, dtype=float))
    return {**{f"p{p}": float(np.percentile(xs, p)) for p in PERCENTILES}, "max": float(xs[-1])}


def summarize(results: Iterable[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per experiment: ``runs``, ``outcomes`` {outcome: count}, ``fraction_completed``,
    ``worst_max_tilt_deg``, ``loss_of_control`` (flights the guard handed back), ``trips``,
    ``errors``, ``safety_events`` {kind: count} (every non-routine supervisor event),
    ``tracking`` {axis: {rms_error|overshoot_pct|rise_time_s: {p50, p95, max}}} over the
    flights that defined it. Independent of the order the results arrive in."""
    by_exp: dict[str, list[dict[str, Any]]] = {}
    for r in sorted(results, key=lambda r: r["index"]):
        by_exp.setdefault(r["experiment"], []).append(r)
    out: dict[str, dict[str, Any]] = {}
    for exp, rs in by_exp.items():
        outcomes = Counter(r["outcome"] for r in rs)
        events = Counter(k for r in rs for k in r["events"] if k not in ROUTINE_EVENTS)
        tilts = [r["max_tilt_deg"] for r in rs if r["max_tilt_deg"] is not None]
        axes = sorted({ax for r in rs for ax in r["tracking"]})
        tracking = {ax: {f: _stats([r["tracking"][ax][f] for r in rs if ax in r["tracking"]
                                    and r["tracking"][ax][f] is not None])
                         for f in TRACKING_FIELDS} for ax in axes}
        out[exp] = {
            "runs": len(rs),
            "outcomes": dict(sorted(outcomes.items())),
            "fraction_completed": outcomes.get("completed", 0) / len(rs),
            "worst_max_tilt_deg": max(tilts) if tilts else None,
            "loss_of_control": sum(1 for r in rs if "loss_of_control" in r["events"]),
            "trips": sum(1 for r in rs if r["trip"]),
            "errors": outcomes.get("error", 0),
            "safety_events": dict(sorted(events.items())),
            "tracking": tracking,
        }
    return out


def to_markdown(summary: dict[str, dict[str, Any]], setup: dict[str, Any]) -> str:
    """The Markdown summary of a campaign: setup line, then one table row per experiment."""
    lines = ["# Closed-loop campaign", "",
             ", ".join(f"{k}: {v}" for k, v in setup.items()), "",
             ("| experiment | runs | completed | outcomes | worst tilt [deg] | loss of control "
             "| overshoot p50/p95 [%] | rms error p50/p95 |"),
             "|---|---|---|---|---|---|---|---|"]

    def f(v: float | None, nd: int = 2) -> str:
        return "n/a" if v is None else f"{v:.{nd}f}"

    for exp, s in summary.items():
        tr = next(iter(s["tracking"].values()), None)
        ov = f"{f(tr['overshoot_pct']['p50'], 1)} / {f(tr['overshoot_pct']['p95'], 1)}" if tr else "n/a"
        rms = f"{f(tr['rms_error']['p50'], 3)} / {f(tr['rms_error']['p95'], 3)}" if tr else "n/a"
        oc = ", ".join(f"{k} {v}" for k, v in s["outcomes"].items())
        lines.append(f"| {exp} | {s['runs']} | {s['fraction_completed']:.1%} | {oc} | "
                     f"{f(s['worst_max_tilt_deg'], 1)} | {s['loss_of_control']} | {ov} | {rms} |")
    return "\n".join(lines) + "\n"
