"""Pre-flight check for ``fly``: the nominal linear loop (item 1 only, no Monte Carlo).

``preflight(model, controller_config)`` must say ``ok`` before the NDI takes over: the linear
closed loop of the gains on the loaded model stable, every channel with a positive phase margin
and a disk margin above ``min_disk_margin``. Otherwise ``message`` is one line naming the channel
and its margin, and suggests the baseline law and the identification workflow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..config import ControllerConfig
from ..model import Model
from .linear import analyze_nominal, frequency_grid

__all__ = ["PreflightResult", "preflight"]


@dataclass(frozen=True)
class PreflightResult:
    """``ok``: fly may engage the NDI. ``channel``: the weakest (or unstable) channel;
    ``disk_margin`` (alpha, skew 0), ``phase_margin_deg`` [deg], ``gain_margin_db`` [dB] and
    ``delay_margin_s`` [s] of that channel (nan when the loop is unstable); ``stable``: nominal
    closed loop stable; ``message``: one line for the operator."""

    ok: bool
    stable: bool
    channel: str
    disk_margin: float
    phase_margin_deg: float
    gain_margin_db: float
    delay_margin_s: float
    message: str


_ADVICE = ("fly with --controller baseline and identify this vehicle (fly --experiment ..., "
           "identify, analyze), or --force")


def preflight(
    model: Model,
    controller_config: ControllerConfig,
    output: str | None = None,
    rate_hz: float | None = None,
    plant: Model | None = None,
    min_disk_margin: float = 0.1,
    rates_stage: str | None = None,
) -> PreflightResult:
    """Nominal linear analysis of ``controller_config`` inverting ``model`` (flying ``plant``,
    default the same) in output stage ``output`` (default the config's) at ``rate_hz`` (default
    the config's). Pure; tens of milliseconds."""
    stage = output or controller_config.output
    hz = float(rate_hz or controller_config.rate_hz)
    w = frequency_grid(1.0 / hz, n=300)
    nom, _cl = analyze_nominal(model, controller_config, plant, stage, hz, omega=w,
                               rates_stage=rates_stage)
    if not nom.stable:
        ch = nom.weakest_channel or "?"
        return PreflightResult(
            False, False, ch, math.nan, math.nan, math.nan, math.nan,
            f"pre-flight: the linear {stage}-stage loop of model {model.name!r} is UNSTABLE "
            f"(channel {ch}, spectral radius {nom.spectral_radius:.3f}); {_ADVICE}")
    m = nom.margins[nom.weakest_channel]
    bad = [c for c, mc in nom.margins.items() if not (mc.phase_margin_deg > 0.0)]
    ch = bad[0] if bad else nom.weakest_channel
    m = nom.margins[ch]
    ok = not bad and m.disk_margin >= min_disk_margin
    pm = m.phase_margin_deg
    line = (f"channel {ch}: disk margin {m.disk_margin:.2f}, phase margin "
            f"{pm:.0f} deg, gain margin {m.gain_margin_db:.1f} dB, delay margin "
            f"{m.delay_margin_s * 1e3:.0f} ms")
    if ok:
        msg = f"pre-flight: linear {stage}-stage loop stable; weakest {line}"
    else:
        msg = f"pre-flight: linear {stage}-stage loop without margin, {line}; {_ADVICE}"
    return PreflightResult(ok, True, ch, m.disk_margin, pm, m.gain_margin_db, m.delay_margin_s, msg)
