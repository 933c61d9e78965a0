"""Loss-of-control guard: is the law that flies visibly failing to control the vehicle?

Why: on real PX4 (SIH quadrotor, stock parameters) the ANT-X model's rates stage flew a limit
cycle of +-15-21 deg in roll/pitch and +-150-215 deg/s in body rate, alternating every ~0.25 s
with the rate setpoints saturated, for 40 s. The soft limits saw it late (tilt 30 deg at 7.5 s)
and only "held" under the same unstable law. The guard looks for the signature of that failure
every tick and the supervisor hands back to PX4's own controller when it trips.

Detectors, each over a sliding window of ``window_s`` (``GuardConfig``), any one trips:

==========================  ===============================================  =====================
kind                        quantity over the window                         trips when
==========================  ===============================================  =====================
saturation                  fraction of ticks with a roll or pitch rate      > saturation_fraction
                            (or torque) setpoint at its limit
attitude_oscillation        RMS of the band-passed (band_hz) roll / pitch    > attitude_oscillation
                            error, commanded minus measured [rad]
rate_oscillation            RMS of the band-passed roll / pitch rate         > rate_oscillation
                            [rad/s]
rate_error_oscillation      RMS of the band-passed rate setpoint minus rate  > rate_error_oscillation
                            (rates stage) [rad/s]
tracking_error              roll / pitch error beyond tracking_error on      every tick of the
                            every tick of the window                         window
==========================  ===============================================  =====================

An oscillation detector also needs ``min_swings`` half-cycles of the band-passed signal, each
peaking above half the amplitude of a sinusoid at the limit, within the last ``swing_window_s``:
an oscillation, not the one-sided burst of a setpoint step (the baseline's tilt setpoint jumps
at a velocity doublet's step). While an output-stage excitation (sweep, PRBS) moves the vehicle
on purpose, the supervisor multiplies the oscillation limits by ``excitation_factor``.

Window sums are divided by the full window length even before it has filled, so a detector can
trip only once enough of the window shows the failure (never on a half-empty window's noise);
the first ``arm_delay_s`` after a law takes over is not evaluated (bumpless switch transients).
The band-pass is a first-order Butterworth band-pass (one biquad, ``scipy.signal.butter``,
designed once for the control rate) started at its steady state for the first sample. The
dominant frequency reported is rms(y')/rms(y)/(2 pi) of the band-passed attitude error y
(exact for a sinusoid, and meaningful on a fraction of a cycle, unlike zero crossings).

Pure: no clock, no I/O; one :meth:`Guard.update` per tick (a few microseconds).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from ..config import GuardConfig

__all__ = ["Guard", "GuardSample", "GuardTrip"]

_HALF_SQRT2 = 0.5 * math.sqrt(2.0)


@dataclass(frozen=True, slots=True)
class GuardSample:
    """One tick as the guard sees it. Errors are commanded minus measured [rad]."""

    t_s: float
    p_rad_s: float
    q_rad_s: float
    roll_err_rad: float
    pitch_err_rad: float
    saturated: bool
    #: the roll/pitch rate setpoints sent [rad/s] (rates stage; NaN in the torque stage)
    p_sp_rad_s: float = math.nan
    q_sp_rad_s: float = math.nan


@dataclass(frozen=True, slots=True)
class GuardTrip:
    """Why the guard tripped: ``kind`` (table above), ``value`` vs ``limit`` (SI), a one-line
    ``message`` for the operator, and the figures of every detector at that tick."""

    kind: str
    value: float
    limit: float
    message: str
    saturated_s: float
    oscillation_hz: float


class _Biquad:
    """Direct form II transposed, one second-order section."""

    __slots__ = ("a1", "a2", "b0", "b1", "b2", "z1", "z2")

    def __init__(self, sos: tuple[float, ...]) -> None:
        self.b0, self.b1, self.b2, _a0, self.a1, self.a2 = sos
        self.z1 = self.z2 = 0.0

    def start(self, x: float, zi: tuple[float, float]) -> None:
        self.z1, self.z2 = zi[0] * x, zi[1] * x

    def __call__(self, x: float) -> float:
        y = self.b0 * x + self.z1
        self.z1 = self.b1 * x - self.a1 * y + self.z2
        self.z2 = self.b2 * x - self.a2 * y
        return y


class _Window:
    """Running sum over the last ``n`` values (a ring, O(1) per push)."""

    __slots__ = ("buf", "i", "sum")

    def __init__(self, n: int) -> None:
        self.buf = [0.0] * n
        self.i = 0
        self.sum = 0.0

    def push(self, x: float) -> None:
        b = self.buf
        self.sum += x - b[self.i]
        b[self.i] = x
        self.i = (self.i + 1) % len(b)


class Guard:
    """The guard of one flight. ``rate_hz``: the control rate (sets the window in ticks and the
    band-pass design). Call :meth:`restart` when a law takes over, :meth:`update` every tick."""

    def __init__(self, cfg: GuardConfig, rate_hz: float) -> None:
        from scipy.signal import butter, sosfilt_zi

        self.cfg = cfg
        self.rate_hz = float(rate_hz)
        self.n = max(2, round(cfg.window_s * rate_hz))
        lo, hi = cfg.band_hz
        hi = min(hi, 0.45 * rate_hz)
        sos = butter(1, [lo, hi], btype="bandpass", fs=rate_hz, output="sos")
        self._sos = tuple(float(x) for x in sos[0])
        zi = sosfilt_zi(sos)[0]
        self._zi = (float(zi[0]), float(zi[1]))
        self._att_lim = math.radians(cfg.attitude_oscillation_deg)
        self._rate_lim = math.radians(cfg.rate_oscillation_deg_s)
        self._track_lim = math.radians(cfg.tracking_error_deg)
        self._rerr_lim = math.radians(cfg.rate_error_oscillation_deg_s)
        #: the largest value of each detector's statistic seen since construction (SI), to read
        #: how far a flight stayed from each threshold
        self.peaks = {"saturation": 0.0, "attitude_oscillation": 0.0, "rate_oscillation": 0.0,
                      "rate_error_oscillation": 0.0, "tracking_error": 0.0}
        self.restart(-math.inf)

    def restart(self, t_s: float) -> None:
        """A law took over at ``t_s``: empty windows, filters restart on the next sample."""
        self.t0 = t_s
        self._fresh = True
        # roll err, pitch err, p, q, p_sp - p, q_sp - q
        self._f = [_Biquad(self._sos) for _ in range(6)]
        n = self.n
        self._sq = [_Window(n) for _ in range(6)]
        self._sat = _Window(n)
        self._beyond = [_Window(n), _Window(n)]
        self._dsq = [_Window(n), _Window(n)]
        self._prev: tuple[float, float] | None = None
        # swings: per signal, the sign of the current half-cycle, its peak, and the end times
        # of the recent half-cycles whose peak was large (an oscillation, not a transient)
        self._sign = [0.0] * 6
        self._peak = [0.0] * 6
        self._swings: list[deque[float]] = [deque() for _ in range(6)]
        self.tripped: GuardTrip | None = None

    def update(self, s: GuardSample, scale: float = 1.0) -> GuardTrip | None:
        """Feed one tick; the trip (once, then latched) or None. ``scale`` multiplies the
        oscillation limits (the supervisor passes ``excitation_factor`` while an output-stage
        excitation moves the vehicle on purpose)."""
        if self.tripped is not None or not self.cfg.enabled:
            return None
        xs4 = (s.roll_err_rad, s.pitch_err_rad, s.p_rad_s, s.q_rad_s)
        if not all(math.isfinite(x) for x in xs4):
            return None          # non-finite input is the interlocks' business (non_finite)
        ep = s.p_sp_rad_s - s.p_rad_s
        eq = s.q_sp_rad_s - s.q_rad_s
        xs = (*xs4, ep if math.isfinite(ep) else 0.0, eq if math.isfinite(eq) else 0.0)   # NaN (torque stage): 0
        f = self._f
        if self._fresh:
            for filt, x in zip(f, xs):
                filt.start(x, self._zi)
            self._fresh = False
        ys = [filt(x) for filt, x in zip(f, xs)]
        for w, y in zip(self._sq, ys):
            w.push(y * y)
        self._count_swings(s.t_s, ys, scale)
        self._sat.push(1.0 if s.saturated else 0.0)
        lim = self._track_lim
        self._beyond[0].push(1.0 if abs(s.roll_err_rad) > lim else 0.0)
        self._beyond[1].push(1.0 if abs(s.pitch_err_rad) > lim else 0.0)
        # derivative of the band-passed attitude errors, for the dominant frequency
        if self._prev is not None:
            r = self.rate_hz
            d0, d1 = (ys[0] - self._prev[0]) * r, (ys[1] - self._prev[1]) * r
            self._dsq[0].push(d0 * d0)
            self._dsq[1].push(d1 * d1)
        self._prev = (ys[0], ys[1])
        if s.t_s - self.t0 < self.cfg.arm_delay_s:
            return None
        return self._verdict(s.t_s, scale)

    def _count_swings(self, t: float, ys: list[float], scale: float) -> None:
        # a half-cycle counts when its peak reaches half the amplitude of a sinusoid whose RMS
        # is the limit (sqrt(2)/2 limit)
        a, r, e = (x * scale * _HALF_SQRT2 for x in (self._att_lim, self._rate_lim, self._rerr_lim))
        amp = (a, a, r, r, e, e)
        horizon = t - self.cfg.swing_window_s
        for k, y in enumerate(ys):
            sign = 1.0 if y > 0.0 else -1.0
            if sign != self._sign[k]:
                if self._peak[k] >= amp[k]:
                    self._swings[k].append(t)
                self._sign[k] = sign
                self._peak[k] = 0.0
            a = abs(y)
            self._peak[k] = max(self._peak[k], a)
            q = self._swings[k]
            while q and q[0] < horizon:
                q.popleft()

    def _oscillating(self, k0: int, k1: int) -> int:
        return max(len(self._swings[k0]), len(self._swings[k1]))

    def _verdict(self, t: float, scale: float) -> GuardTrip | None:
        n, cfg = self.n, self.cfg
        window_s = n / self.rate_hz
        sat_frac = self._sat.sum / n
        att_rms = math.sqrt(max(self._sq[0].sum, self._sq[1].sum, 0.0) / n)
        rate_rms = math.sqrt(max(self._sq[2].sum, self._sq[3].sum, 0.0) / n)
        rerr_rms = math.sqrt(max(self._sq[4].sum, self._sq[5].sum, 0.0) / n)
        beyond = max(self._beyond[0].sum, self._beyond[1].sum) / n
        # dominant frequency of the larger attitude error: rms(y')/rms(y) = omega for a sinusoid
        k = 0 if self._sq[0].sum >= self._sq[1].sum else 1
        y2 = self._sq[k].sum
        freq = math.sqrt(max(self._dsq[k].sum, 0.0) / y2) / (2.0 * math.pi) if y2 > 0.0 else 0.0
        sat_s = self._sat.sum / self.rate_hz
        pk = self.peaks
        pk["saturation"] = max(pk["saturation"], sat_frac)
        pk["attitude_oscillation"] = max(pk["attitude_oscillation"], att_rms)
        pk["rate_oscillation"] = max(pk["rate_oscillation"], rate_rms)
        pk["rate_error_oscillation"] = max(pk["rate_error_oscillation"], rerr_rms)
        pk["tracking_error"] = max(pk["tracking_error"], beyond)
        kind = ""
        if sat_frac > cfg.saturation_fraction:
            kind, value, limit = "saturation", sat_frac, cfg.saturation_fraction
        elif att_rms > self._att_lim * scale and self._oscillating(0, 1) >= cfg.min_swings:
            kind, value, limit = "attitude_oscillation", att_rms, self._att_lim * scale
        elif rate_rms > self._rate_lim * scale and self._oscillating(2, 3) >= cfg.min_swings:
            kind, value, limit = "rate_oscillation", rate_rms, self._rate_lim * scale
        elif rerr_rms > self._rerr_lim * scale and self._oscillating(4, 5) >= cfg.min_swings:
            kind, value, limit = "rate_error_oscillation", rerr_rms, self._rerr_lim * scale
        elif beyond >= 1.0 - 1e-9:
            kind, value, limit = "tracking_error", beyond, 1.0
        if not kind:
            return None
        parts = []
        if sat_s > 0.0:
            parts.append(f"rate setpoint saturated {sat_s:.2f} s of {window_s:.2f}")
        if att_rms > 0.5 * self._att_lim:
            parts.append(f"attitude oscillating at {freq:.1f} Hz ({math.degrees(att_rms):.1f} deg rms)")
        if rate_rms > 0.5 * self._rate_lim:
            parts.append(f"rates {math.degrees(rate_rms):.0f} deg/s rms")
        if rerr_rms > 0.5 * self._rerr_lim:
            parts.append(f"rate setpoint not followed ({math.degrees(rerr_rms):.0f} deg/s rms error)")
        if beyond > 0.5:
            parts.append(f"attitude error > {cfg.tracking_error_deg:g} deg")
        self.tripped = GuardTrip(kind, value, limit, "loss of control: " + ", ".join(parts or [kind]),
                                 sat_s, freq)
        return self.tripped
