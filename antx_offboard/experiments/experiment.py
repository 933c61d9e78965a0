"""The :class:`Experiment` record: what to excite, where, how hard, for how long. Pure.

An experiment holds hover (``trim: hover_hold``: the NDI loops keep the engage position and yaw)
for ``settle_s``, runs its excitation signal for ``excite_s`` (the signal's duration), then holds
again for ``recover_s``. The excitation goes in at one of two places (thesis section 3: closed-loop
injection; section 4.3: velocity and yaw doublets):

- ``injection: output``: added to the output stage of the controller on ``channel``
  (roll/pitch/yaw/thrust). Its amplitude depends on the stage: ``rates`` -> rad/s on the body-rate
  setpoint, ``torque`` -> normalized torque; thrust is normalized thrust in both stages.
- ``injection: reference``: a body-velocity (u/v/w [m/s]) or yaw-angle offset (``yaw_angle``
  [rad], from the trim yaw captured at engage) reference.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from ..errors import ConfigError
from ..excitation import Signal, Sweep

__all__ = ["AXES", "CHANNELS", "INJECTIONS", "OUTPUT_STAGES", "TRIMS", "Experiment"]

AXES = ("longitudinal", "lateral", "directional", "vertical")
INJECTIONS = ("output", "reference")
OUTPUT_STAGES = ("rates", "torque")
TRIMS = ("hover_hold",)

#: channel -> (axis it excites, injection point, unit of its amplitude per stage)
CHANNELS: dict[str, tuple[str, str, dict[str, str]]] = {
    "pitch": ("longitudinal", "output", {"rates": "rad/s", "torque": "normalized"}),
    "roll": ("lateral", "output", {"rates": "rad/s", "torque": "normalized"}),
    "yaw": ("directional", "output", {"rates": "rad/s", "torque": "normalized"}),
    "thrust": ("vertical", "output", {"rates": "normalized", "torque": "normalized"}),
    "u": ("longitudinal", "reference", {"rates": "m/s", "torque": "m/s"}),
    "v": ("lateral", "reference", {"rates": "m/s", "torque": "m/s"}),
    "w": ("vertical", "reference", {"rates": "m/s", "torque": "m/s"}),
    "yaw_angle": ("directional", "reference", {"rates": "rad", "torque": "rad"}),
}


@dataclass(frozen=True)
class Experiment:
    """One identification or tracking experiment.

    ``signal`` is the excitation shape at unit amplitude, a pure function of the time since the
    excitation started; :meth:`signal_for` gives it scaled to an output stage's amplitude.
    ``amplitude`` has one entry per output stage (``rates``, ``torque``) in the units of
    :attr:`units`; reference and thrust experiments have the same value in both.
    ``limits`` are overrides of :class:`antx_offboard.config.SafetyLimits` fields for this
    experiment (validated against the field ranges); ``source`` is the file it came from.
    """

    name: str
    description: str
    axis: str
    channel: str
    injection: str
    signal: Signal
    amplitude: Mapping[str, float]
    settle_s: float
    recover_s: float
    limits: Mapping[str, float] = field(default_factory=dict)
    trim: str = "hover_hold"
    source: str = ""

    @property
    def kind(self) -> str:
        """Signal family: ``sweep``, ``prbs``, ``doublet`` or ``3211``."""
        return self.signal.kind

    @property
    def excite_s(self) -> float:
        return self.signal.duration_s

    @property
    def total_s(self) -> float:
        """Planned duration, settle + excite + recover [s]."""
        return self.settle_s + self.excite_s + self.recover_s

    @property
    def band_hz(self) -> tuple[float, float]:
        """Designed frequency band of the excitation [Hz]."""
        return self.signal.band_hz

    @property
    def units(self) -> dict[str, str]:
        """Unit of the amplitude per output stage."""
        return dict(CHANNELS[self.channel][2])

    def amplitude_for(self, stage: str) -> float:
        """Amplitude used with output stage ``stage`` (``rates`` or ``torque``)."""
        if stage not in OUTPUT_STAGES:
            raise ConfigError(f"output stage {stage!r} is not one of {', '.join(OUTPUT_STAGES)}")
        return self.amplitude[stage]

    def signal_for(self, stage: str) -> Signal:
        """The excitation signal scaled to ``stage``'s amplitude (injected units)."""
        return self.signal.with_amplitude(self.amplitude_for(stage))

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready description (CLI ``--json``, flight-log metadata)."""
        sig = self.signal.params()
        sig.pop("amplitude", None)
        lo, hi = self.band_hz
        return {
            "name": self.name,
            "description": self.description,
            "axis": self.axis,
            "channel": self.channel,
            "injection": self.injection,
            "kind": self.kind,
            "trim": self.trim,
            "signal": sig,
            "amplitude": dict(self.amplitude),
            "units": self.units,
            "settle_s": self.settle_s,
            "excite_s": self.excite_s,
            "recover_s": self.recover_s,
            "total_s": self.total_s,
            "band_hz": [lo, hi],
            "limits": dict(self.limits),
            "source": self.source,
        }

    def summary(self) -> str:
        """One human line, e.g. ``quadratic_sweep 0.5-15 Hz, 80 s``."""
        lo, hi = self.band_hz
        if isinstance(self.signal, Sweep):
            return f"{self.signal.type} {lo:g}-{hi:g} Hz"
        return self.signal.type
