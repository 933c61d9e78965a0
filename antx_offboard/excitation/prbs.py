"""Pseudo-random binary sequence: a maximum-length sequence (scipy.signal.max_len_seq's).

Order ``n`` gives ``N = 2^n - 1`` bits, each held for ``bit_s``; the value is ``+amplitude`` for a
1 bit and ``-amplitude`` for a 0 bit, repeated ``periods`` times. Period ``N * bit_s``.

Its power spectrum is a line spectrum at multiples of ``1 / (N bit_s)`` under the envelope
``sinc^2(f bit_s)`` (first null at ``1 / bit_s``, -3 dB at about ``0.44 / bit_s``). The designed
band is ``(1 / period_s, 1 / (2.5 bit_s))``: from the lowest line to where the envelope is still
within about 2.4 dB of its DC value (the usual rule of thumb for identification).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import numpy as np

from .base import SignalParameterError, check_finite

__all__ = ["Prbs", "max_len_seq"]

#: scipy.signal.max_len_seq's default feedback taps (scipy/signal/_max_len_seq.py ``_mls_taps``,
#: the first option per length of the New Wave Instruments table), for the orders Prbs accepts
_MLS_TAPS: dict[int, tuple[int, ...]] = {
    2: (1,), 3: (2,), 4: (3,), 5: (3,), 6: (5,), 7: (6,), 8: (7, 6, 1), 9: (5,), 10: (7,),
    11: (9,), 12: (11, 10, 4), 13: (12, 11, 8), 14: (13, 12, 2), 15: (14,), 16: (15, 13, 4)}


def max_len_seq(order: int) -> list[int]:
    """The 0/1 bits of ``scipy.signal.max_len_seq(order)[0]``: its taps, its all-ones start
    state, its shift register (``_max_len_seq_inner``), bit for bit (tests/test_excitation.py
    compares every order). Written out because importing scipy.signal was ~1 s of CPU and
    0.7 s of wall at the start of every PRBS flight, for a 20-line loop (3-6x that on a
    companion computer)."""
    taps = _MLS_TAPS[order]
    state = [1] * order
    seq = []
    idx = 0
    for _ in range(2**order - 1):
        feedback = state[idx]
        seq.append(feedback)
        for tap in taps:
            feedback ^= state[(tap + idx) % order]
        state[idx] = feedback
        idx = (idx + 1) % order
    return seq

#: Bit boundaries are computed with this tolerance [bits], so that ``t = k * bit_s`` computed in
#: floating point lands in bit ``k`` and not in bit ``k - 1``.
_BIT_EPS = 1e-9


@dataclass(frozen=True)
class Prbs:
    """PRBS of ``order`` bits (``2 <= order <= 16``), bit time ``bit_s`` [s], ``periods`` repeats."""

    type: ClassVar[str] = "prbs"
    kind: ClassVar[str] = "prbs"

    order: int
    bit_s: float
    periods: int = 1
    amplitude: float = 1.0

    _levels: tuple[float, ...] = field(init=False, repr=False, compare=False)
    _array: np.ndarray = field(init=False, repr=False, compare=False)
    _inv_bit: float = field(init=False, repr=False, compare=False)
    _n: int = field(init=False, repr=False, compare=False)
    _duration: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("order", "periods"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise SignalParameterError(name, f"expected an integer, got {v!r}")
        check_finite(self, "bit_s", "amplitude")
        if not 2 <= self.order <= 16:
            raise SignalParameterError("order", f"must be in [2, 16], got {self.order}")
        if self.periods < 1:
            raise SignalParameterError("periods", f"must be >= 1, got {self.periods}")
        if self.bit_s <= 0.0:
            raise SignalParameterError("bit_s", f"must be > 0 s, got {self.bit_s}")
        unit = 2.0 * np.array(max_len_seq(self.order), dtype=float) - 1.0
        object.__setattr__(self, "_levels", tuple(float(self.amplitude * u) for u in unit))
        object.__setattr__(self, "_array", self.amplitude * unit)
        object.__setattr__(self, "_inv_bit", 1.0 / self.bit_s)
        object.__setattr__(self, "_n", len(unit))
        object.__setattr__(self, "_duration", self.periods * len(unit) * self.bit_s)

    @property
    def length(self) -> int:
        """Bits per period, ``2^order - 1``."""
        return self._n

    @property
    def period_s(self) -> float:
        return self._n * self.bit_s

    @property
    def duration_s(self) -> float:
        return self._duration

    @property
    def band_hz(self) -> tuple[float, float]:
        return (1.0 / self.period_s, 1.0 / (2.5 * self.bit_s))

    @property
    def sequence(self) -> np.ndarray:
        """One period of the levels (+-amplitude), a copy."""
        return self._array.copy()

    def __call__(self, t_s: float) -> float:
        if t_s < 0.0 or t_s >= self._duration:
            return 0.0
        k = math.floor(t_s * self._inv_bit + _BIT_EPS)
        return self._levels[k % self._n]

    def samples(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        k = np.floor(t * self._inv_bit + _BIT_EPS).astype(np.int64)
        out = self._array[np.mod(k, self._n)]
        return np.where((t >= 0.0) & (t < self._duration), out, 0.0)

    def with_amplitude(self, amplitude: float) -> "Prbs":
        return replace(self, amplitude=float(amplitude))

    def params(self) -> dict[str, Any]:
        return {"type": self.type, "order": self.order, "bit_s": self.bit_s,
                "periods": self.periods, "amplitude": self.amplitude}
