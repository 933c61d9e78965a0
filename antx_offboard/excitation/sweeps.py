"""Frequency sweeps (chirps) with raised-cosine fade-in and fade-out.

The phase laws are exactly those of :func:`scipy.signal.chirp` (``t1 = duration_s``), output
``amplitude * w(t) * cos(phase(t) + phi)``, with ``w`` the fade taper of
:func:`antx_offboard.excitation.base.fade_envelope`. ``phi_deg`` defaults to -90 deg so the sweep
starts as a sine (zero at ``t = 0`` even without a fade).

Instantaneous frequency ``f(t) = phase'(t) / (2 pi)`` [Hz]:

- linear:      ``f0 + (f1 - f0) t / T``
- quadratic:   ``f0 + (f1 - f0) (t / T)^2`` (``vertex_zero``, the default: slow at the low end,
  which gives the low frequencies the longest dwell, as in the thesis's long quadratic sweep,
  section 3.1), else ``f1 - (f1 - f0) ((T - t) / T)^2``
- logarithmic: ``f0 (f1 / f0)^(t / T)``

The designed band is ``(min(f0, f1), max(f0, f1))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import numpy as np

from .base import SignalParameterError, check_finite, fade_envelope_samples

__all__ = ["LinearSweep", "LogSweep", "QuadraticSweep", "Sweep"]

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Sweep:
    """Base of the sweeps. Parameters: start/end frequency [Hz], duration [s], amplitude,
    fade-in/fade-out lengths [s] (included in ``duration_s``), phase offset [deg]."""

    type: ClassVar[str] = ""
    kind: ClassVar[str] = "sweep"
    #: scipy.signal.chirp ``method`` name of this law.
    method: ClassVar[str] = ""

    f_start_hz: float
    f_end_hz: float
    duration_s: float
    amplitude: float = 1.0
    fade_in_s: float = 0.0
    fade_out_s: float = 0.0
    phi_deg: float = -90.0

    _phi: float = field(init=False, repr=False, compare=False)
    _fade_out_from: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_finite(self, "f_start_hz", "f_end_hz", "duration_s", "amplitude", "fade_in_s",
                     "fade_out_s", "phi_deg")
        if self.f_start_hz <= 0.0:
            raise SignalParameterError("f_start_hz", f"must be > 0 Hz, got {self.f_start_hz}")
        if self.f_end_hz <= 0.0:
            raise SignalParameterError("f_end_hz", f"must be > 0 Hz, got {self.f_end_hz}")
        if self.f_end_hz == self.f_start_hz:
            raise SignalParameterError("f_end_hz", f"must differ from f_start_hz ({self.f_start_hz} Hz)")
        if self.duration_s <= 0.0:
            raise SignalParameterError("duration_s", f"must be > 0 s, got {self.duration_s}")
        if self.fade_in_s < 0.0:
            raise SignalParameterError("fade_in_s", f"must be >= 0 s, got {self.fade_in_s}")
        if self.fade_out_s < 0.0:
            raise SignalParameterError("fade_out_s", f"must be >= 0 s, got {self.fade_out_s}")
        if self.fade_in_s + self.fade_out_s > self.duration_s:
            raise SignalParameterError(
                "fade_out_s",
                f"fade_in_s + fade_out_s = {self.fade_in_s + self.fade_out_s} s exceeds duration_s = {self.duration_s} s",
            )
        object.__setattr__(self, "_phi", math.radians(self.phi_deg))
        object.__setattr__(self, "_fade_out_from", self.duration_s - self.fade_out_s)
        self._precompute()

    def _precompute(self) -> None:  # pragma: no cover - overridden
        pass

    # -- law, overridden -------------------------------------------------------------
    def phase(self, t_s: float) -> float:
        """Phase [rad] at ``t_s`` (without ``phi``), scipy.signal.chirp's law."""
        raise NotImplementedError

    def phases(self, t: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def frequency_hz(self, t_s: float) -> float:
        """Instantaneous (designed) frequency [Hz] at ``t_s`` (clamped to [0, duration_s])."""
        raise NotImplementedError

    def frequencies_hz(self, t: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`frequency_hz`."""
        raise NotImplementedError

    # -- common ----------------------------------------------------------------------
    def __call__(self, t_s: float) -> float:
        if t_s < 0.0 or t_s > self.duration_s:
            return 0.0
        if t_s < self.fade_in_s:
            w = 0.5 - 0.5 * math.cos(math.pi * t_s / self.fade_in_s)
        elif t_s > self._fade_out_from:
            w = 0.5 - 0.5 * math.cos(math.pi * (self.duration_s - t_s) / self.fade_out_s)
        else:
            w = 1.0
        return self.amplitude * w * math.cos(self.phase(t_s) + self._phi)

    def samples(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        w = fade_envelope_samples(t, self.duration_s, self.fade_in_s, self.fade_out_s)
        tc = np.clip(t, 0.0, self.duration_s)
        return self.amplitude * w * np.cos(self.phases(tc) + self._phi)

    def envelope(self, t: np.ndarray) -> np.ndarray:
        """The designed amplitude envelope ``amplitude * w(t)``."""
        return abs(self.amplitude) * fade_envelope_samples(t, self.duration_s, self.fade_in_s,
                                                           self.fade_out_s)

    @property
    def band_hz(self) -> tuple[float, float]:
        return (min(self.f_start_hz, self.f_end_hz), max(self.f_start_hz, self.f_end_hz))

    def with_amplitude(self, amplitude: float) -> "Sweep":
        return replace(self, amplitude=float(amplitude))

    def params(self) -> dict[str, Any]:
        return {
            "type": self.type, "f_start_hz": self.f_start_hz, "f_end_hz": self.f_end_hz,
            "duration_s": self.duration_s, "amplitude": self.amplitude,
            "fade_in_s": self.fade_in_s, "fade_out_s": self.fade_out_s, "phi_deg": self.phi_deg,
        }

    def _clamp(self, t_s: float) -> float:
        return 0.0 if t_s < 0.0 else (self.duration_s if t_s > self.duration_s else t_s)


@dataclass(frozen=True)
class LinearSweep(Sweep):
    """Linear chirp: ``f(t) = f0 + (f1 - f0) t / T``."""

    type: ClassVar[str] = "linear_sweep"
    method: ClassVar[str] = "linear"

    _beta: float = field(init=False, repr=False, compare=False)

    def _precompute(self) -> None:
        object.__setattr__(self, "_beta", (self.f_end_hz - self.f_start_hz) / self.duration_s)

    def phase(self, t_s: float) -> float:
        return _TWO_PI * (self.f_start_hz * t_s + 0.5 * self._beta * t_s * t_s)

    def phases(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return _TWO_PI * (self.f_start_hz * t + 0.5 * self._beta * t * t)

    def frequency_hz(self, t_s: float) -> float:
        t = 0.0 if t_s < 0.0 else (self.duration_s if t_s > self.duration_s else t_s)  # _clamp
        return self.f_start_hz + self._beta * t

    def frequencies_hz(self, t: np.ndarray) -> np.ndarray:
        return self.f_start_hz + self._beta * np.clip(np.asarray(t, dtype=float), 0.0, self.duration_s)


@dataclass(frozen=True)
class QuadraticSweep(Sweep):
    """Quadratic chirp (the thesis's long-duration sweep, section 3.1).

    ``vertex_zero=True``: ``f(t) = f0 + (f1 - f0) (t/T)^2``; else the parabola's vertex is at
    ``t = T``: ``f(t) = f1 - (f1 - f0) ((T - t)/T)^2``. Same as scipy.signal.chirp(method="quadratic").
    """

    type: ClassVar[str] = "quadratic_sweep"
    method: ClassVar[str] = "quadratic"

    vertex_zero: bool = True

    _beta: float = field(init=False, repr=False, compare=False)
    _c: float = field(init=False, repr=False, compare=False)

    def _precompute(self) -> None:
        if not isinstance(self.vertex_zero, bool):
            raise SignalParameterError("vertex_zero", f"expected true/false, got {self.vertex_zero!r}")
        beta = (self.f_end_hz - self.f_start_hz) / (self.duration_s ** 2)
        object.__setattr__(self, "_beta", beta)
        object.__setattr__(self, "_c", beta * self.duration_s ** 3 / 3.0)

    def phase(self, t_s: float) -> float:
        if self.vertex_zero:
            return _TWO_PI * (self.f_start_hz * t_s + self._beta * t_s * t_s * t_s / 3.0)
        r = self.duration_s - t_s
        return _TWO_PI * (self.f_end_hz * t_s + self._beta * r * r * r / 3.0 - self._c)

    def phases(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if self.vertex_zero:
            return _TWO_PI * (self.f_start_hz * t + self._beta * t ** 3 / 3.0)
        return _TWO_PI * (self.f_end_hz * t + self._beta * (self.duration_s - t) ** 3 / 3.0 - self._c)

    def frequency_hz(self, t_s: float) -> float:
        t = 0.0 if t_s < 0.0 else (self.duration_s if t_s > self.duration_s else t_s)  # _clamp
        if self.vertex_zero:
            return self.f_start_hz + self._beta * t * t
        r = self.duration_s - t
        return self.f_end_hz - self._beta * r * r

    def frequencies_hz(self, t: np.ndarray) -> np.ndarray:
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration_s)
        if self.vertex_zero:
            return self.f_start_hz + self._beta * t * t
        return self.f_end_hz - self._beta * (self.duration_s - t) ** 2

    def params(self) -> dict[str, Any]:
        return super().params() | {"vertex_zero": self.vertex_zero}


@dataclass(frozen=True)
class LogSweep(Sweep):
    """Logarithmic (exponential) chirp: ``f(t) = f0 (f1/f0)^(t/T)``, equal time per octave."""

    type: ClassVar[str] = "log_sweep"
    method: ClassVar[str] = "logarithmic"

    _k: float = field(init=False, repr=False, compare=False)
    _scale: float = field(init=False, repr=False, compare=False)

    def _precompute(self) -> None:
        ratio = self.f_end_hz / self.f_start_hz
        # (f1/f0)^(t/T) = exp(k t), k = ln(f1/f0)/T; phase = 2 pi f0 (exp(k t) - 1) / k
        k = math.log(ratio) / self.duration_s
        object.__setattr__(self, "_k", k)
        object.__setattr__(self, "_scale", _TWO_PI * self.f_start_hz / k)

    def phase(self, t_s: float) -> float:
        return self._scale * (math.exp(self._k * t_s) - 1.0)

    def phases(self, t: np.ndarray) -> np.ndarray:
        return self._scale * (np.exp(self._k * np.asarray(t, dtype=float)) - 1.0)

    def frequency_hz(self, t_s: float) -> float:
        t = 0.0 if t_s < 0.0 else (self.duration_s if t_s > self.duration_s else t_s)  # _clamp
        return self.f_start_hz * math.exp(self._k * t)

    def frequencies_hz(self, t: np.ndarray) -> np.ndarray:
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration_s)
        return self.f_start_hz * np.exp(self._k * t)
