"""Multistep inputs: doublet and 3-2-1-1.

Piecewise-constant pulses of width ``w_i * pulse_s`` and sign ``s_i``; each pulse holds on the
half-open interval ``[t_i, t_i + w_i pulse_s)``, zero before the first and after the last.

- doublet: ``+A`` for ``T``, ``-A`` for ``T`` (``w = 1, 1``; duration ``2 T``);
- 3-2-1-1: ``+A`` 3T, ``-A`` 2T, ``+A`` T, ``-A`` T (duration ``7 T``).

Designed band: the half-power band of the energy spectrum ``|X(f)|^2`` around its peak,
``X(f) = A sum_i s_i (exp(-j 2 pi f t_i) - exp(-j 2 pi f t_{i+1})) / (j 2 pi f)``. For the
doublet ``|X(f)| = 2 A sin^2(pi f T) / (pi f)``, peak where ``tan x = 2 x`` (``x = pi f T``),
about ``0.371 / T``. The band scales as ``1 / T``; it is computed once per pulse shape.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any, ClassVar

import numpy as np

from .base import SignalParameterError, check_finite

__all__ = ["Doublet", "Multistep", "Multistep3211", "multistep_spectrum"]

_EPS_S = 1e-12


def multistep_spectrum(f_hz: np.ndarray, signs: tuple[int, ...], widths: tuple[float, ...],
                       pulse_s: float = 1.0, amplitude: float = 1.0) -> np.ndarray:
    """``|X(f)|`` of the pulse train (Fourier transform magnitude, units of amplitude * s)."""
    f = np.asarray(f_hz, dtype=float)
    edges = np.concatenate([[0.0], np.cumsum(widths)]) * pulse_s
    w = 2.0 * np.pi * f[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        terms = np.asarray(signs) * (np.exp(-1j * w * edges[:-1]) - np.exp(-1j * w * edges[1:])) / (1j * w)
    x = np.abs(amplitude * terms.sum(axis=-1))
    dc = abs(amplitude * float(np.dot(signs, widths)) * pulse_s)
    return np.where(f == 0.0, dc, x)


@lru_cache(maxsize=16)
def _normalized_band(signs: tuple[int, ...], widths: tuple[float, ...]) -> tuple[float, float]:
    """Half-power band around the energy peak for ``pulse_s = 1`` (so in units of 1/T)."""
    total = float(sum(widths))
    f = np.linspace(1e-4, 4.0 / min(widths), 40001)
    e = multistep_spectrum(f, signs, widths) ** 2
    i = int(np.argmax(e))
    if i == 0 or i == len(f) - 1:  # pragma: no cover - no interior peak for the shapes we ship
        raise SignalParameterError("pulse_s", "spectrum has no interior peak")
    half = 0.5 * e[i]

    def g(x: float) -> float:
        return float(multistep_spectrum(np.array([x]), signs, widths)[0] ** 2 - half)

    lo_i = i
    while lo_i > 0 and e[lo_i] >= half:
        lo_i -= 1
    hi_i = i
    while hi_i < len(f) - 1 and e[hi_i] >= half:
        hi_i += 1
    lo = 0.0 if e[lo_i] >= half else _bisect(g, float(f[lo_i]), float(f[lo_i + 1]), 1e-12 / total)
    hi = _bisect(g, float(f[hi_i - 1]), float(f[hi_i]), 1e-12 / total)
    return (float(lo), float(hi))


def _bisect(g: Any, a: float, b: float, xtol: float) -> float:
    """The root of ``g`` in ``[a, b]`` (signs differ at the ends) to ``xtol``: what
    ``scipy.optimize.brentq`` gives here, by bisection on purpose. The bracket is one grid step
    (1e-4 of the band), so ~30 halvings; importing scipy.optimize for it was 0.3-0.9 s of CPU in
    every doublet flight's start-up (the log's metadata carries the band)."""
    ga = g(a)
    while b - a > xtol:
        m = 0.5 * (a + b)
        gm = g(m)
        if gm == 0.0:
            return m
        if (gm < 0.0) == (ga < 0.0):
            a, ga = m, gm
        else:
            b = m
    return 0.5 * (a + b)


@dataclass(frozen=True)
class Multistep:
    """A pulse train of ``signs`` and relative ``widths`` (in units of ``pulse_s``)."""

    type: ClassVar[str] = ""
    kind: ClassVar[str] = ""
    signs: ClassVar[tuple[int, ...]] = ()
    widths: ClassVar[tuple[float, ...]] = ()

    pulse_s: float
    amplitude: float = 1.0

    _ends: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _thresholds: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _values: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _duration: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_finite(self, "pulse_s", "amplitude")
        if self.pulse_s <= 0.0:
            raise SignalParameterError("pulse_s", f"must be > 0 s, got {self.pulse_s}")
        ends = tuple(float(x) * self.pulse_s for x in np.cumsum(self.widths))
        object.__setattr__(self, "_ends", ends)
        object.__setattr__(self, "_thresholds", tuple(e - _EPS_S * e for e in ends))
        object.__setattr__(self, "_values", tuple(float(s * self.amplitude) for s in self.signs))
        object.__setattr__(self, "_duration", ends[-1])

    @property
    def duration_s(self) -> float:
        return self._duration

    @property
    def band_hz(self) -> tuple[float, float]:
        lo, hi = _normalized_band(self.signs, self.widths)
        return (lo / self.pulse_s, hi / self.pulse_s)

    @property
    def switch_times_s(self) -> tuple[float, ...]:
        """Start of each pulse and the end of the last, [s]."""
        return (0.0, *self._ends)

    def __call__(self, t_s: float) -> float:
        if t_s < 0.0:
            return 0.0
        for end, value in zip(self._thresholds, self._values):
            if t_s < end:
                return value
        return 0.0

    def samples(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        idx = np.searchsorted(np.asarray(self._thresholds), t, side="right")
        vals = np.append(np.asarray(self._values), 0.0)
        return np.where(t < 0.0, 0.0, vals[np.minimum(idx, len(self._values))])

    def spectrum(self, f_hz: np.ndarray) -> np.ndarray:
        """``|X(f)|`` [amplitude * s]."""
        return multistep_spectrum(f_hz, self.signs, self.widths, self.pulse_s, self.amplitude)

    def with_amplitude(self, amplitude: float) -> "Multistep":
        return replace(self, amplitude=float(amplitude))

    def params(self) -> dict[str, Any]:
        return {"type": self.type, "pulse_s": self.pulse_s, "amplitude": self.amplitude}


@dataclass(frozen=True)
class Doublet(Multistep):
    """``+A`` for ``pulse_s``, then ``-A`` for ``pulse_s``."""

    type: ClassVar[str] = "doublet"
    kind: ClassVar[str] = "doublet"
    signs: ClassVar[tuple[int, ...]] = (1, -1)
    widths: ClassVar[tuple[float, ...]] = (1.0, 1.0)


@dataclass(frozen=True)
class Multistep3211(Multistep):
    """3-2-1-1: ``+A`` 3T, ``-A`` 2T, ``+A`` T, ``-A`` T with ``T = pulse_s``."""

    type: ClassVar[str] = "3211"
    kind: ClassVar[str] = "3211"
    signs: ClassVar[tuple[int, ...]] = (1, -1, 1, -1)
    widths: ClassVar[tuple[float, ...]] = (3.0, 2.0, 1.0, 1.0)
