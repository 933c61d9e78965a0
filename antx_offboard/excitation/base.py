"""What every excitation signal shares: the protocol, parameter checks, the fade taper.

A signal is a frozen dataclass of its parameters and a pure function of the time since the
start of the excitation, ``t_s`` [s]. It is zero outside ``[0, duration_s]``. Two evaluation
paths give the same numbers:

- ``signal(t_s) -> float``: scalar, plain ``math``, meant for the control tick (a few us);
- ``signal.samples(t) -> ndarray``: vectorised over a time array, for plots, tests, analysis.

``amplitude`` is in the units of the channel it is injected on (the experiment decides:
rad/s on a rate setpoint, normalized torque or thrust, m/s or rad on a reference).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

__all__ = ["Signal", "SignalParameterError", "check_finite", "fade_envelope", "fade_envelope_samples"]


class SignalParameterError(ValueError):
    """A signal parameter is out of range. ``field`` names the parameter (e.g. ``f_end_hz``)."""

    def __init__(self, field: str, problem: str) -> None:
        super().__init__(f"{field}: {problem}")
        self.field = field
        self.problem = problem


@runtime_checkable
class Signal(Protocol):
    """The shape every signal in :mod:`antx_offboard.excitation` has."""

    #: Name used in experiment YAML files (``signal: {type: ...}``).
    type: ClassVar[str]
    #: Family: "sweep", "prbs", "doublet" or "3211".
    kind: ClassVar[str]
    amplitude: float

    def __call__(self, t_s: float) -> float: ...

    def samples(self, t: np.ndarray) -> np.ndarray: ...

    @property
    def duration_s(self) -> float: ...

    @property
    def band_hz(self) -> tuple[float, float]: ...

    def with_amplitude(self, amplitude: float) -> "Signal": ...

    def params(self) -> dict[str, Any]: ...


def check_finite(obj: object, *names: str) -> None:
    """Raise :class:`SignalParameterError` if a named numeric attribute is not finite."""
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SignalParameterError(name, f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise SignalParameterError(name, f"must be finite, got {value!r}")


def fade_envelope(t_s: float, duration_s: float, fade_in_s: float, fade_out_s: float) -> float:
    """Raised-cosine taper: 0 at both ends, 1 between the fades.

    ``w = (1 - cos(pi t / T_in)) / 2`` over the fade-in, mirrored over the fade-out, 0 outside
    ``[0, duration_s]``. A zero fade length means no taper on that side.
    """
    if t_s < 0.0 or t_s > duration_s:
        return 0.0
    if t_s < fade_in_s:
        return 0.5 - 0.5 * math.cos(math.pi * t_s / fade_in_s)
    rem = duration_s - t_s
    if rem < fade_out_s:
        return 0.5 - 0.5 * math.cos(math.pi * rem / fade_out_s)
    return 1.0


def fade_envelope_samples(t: np.ndarray, duration_s: float, fade_in_s: float,
                          fade_out_s: float) -> np.ndarray:
    """Vectorised :func:`fade_envelope`."""
    t = np.asarray(t, dtype=float)
    w = np.ones_like(t)
    if fade_in_s > 0.0:
        m = t < fade_in_s
        w[m] = 0.5 - 0.5 * np.cos(np.pi * t[m] / fade_in_s)
    if fade_out_s > 0.0:
        rem = duration_s - t
        m = rem < fade_out_s
        w[m] = 0.5 - 0.5 * np.cos(np.pi * rem[m] / fade_out_s)
    w[(t < 0.0) | (t > duration_s)] = 0.0
    return w
