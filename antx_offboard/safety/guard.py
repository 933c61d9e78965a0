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
The band-pass is a first-order Butterworth band-pass (one biquad, designed once for the control
rate, :func:`bandpass_design`: what ``scipy.signal.butter`` and ``sosfilt_zi`` give) started at its steady state for the first sample. The
dominant frequency reported is rms(y')/rms(y)/(2 pi) of the band-passed attitude error y
(exact for a sinusoid, and meaningful on a fraction of a cycle, unlike zero crossings).

Pure: no clock, no I/O; one :meth:`Guard.update` per tick (a few microseconds).
"""

# Maxima are written as comparisons, not max(): a builtin call costs more than the comparison
# in this per-tick path.
# ruff: noqa: FURB136, PLR1730

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from ..config import GuardConfig

__all__ = ["Guard", "GuardSample", "GuardTrip", "bandpass_design"]

_HALF_SQRT2 = 0.5 * math.sqrt(2.0)


def bandpass_design(lo_hz: float, hi_hz: float, fs_hz: float) -> tuple[tuple[float, ...], tuple[float, float]]:
    """``(sos, zi)`` of the first-order Butterworth band-pass ``lo_hz``..``hi_hz`` at ``fs_hz``:
    the section ``(b0, b1, b2, 1, a1, a2)`` of ``scipy.signal.butter(1, [lo, hi], "bandpass",
    fs=fs, output="sos")`` (equal within 1-2 ulp) and its step steady state, what
    ``scipy.signal.sosfilt_zi`` computes (tests/test_guard.py checks both against scipy).

    Written out by hand on purpose: importing scipy.signal for these six numbers was 0.6-0.8 s
    of every flight's start-up here (several seconds on a companion computer), and the design
    is closed form. The same steps as scipy: frequencies pre-warped for the bilinear transform
    (normalised sample rate 2, ``s = 4 (z - 1) / (z + 1)``), the low-pass prototype 1/(s + 1)
    moved to the band (H(s) = bw s / (s^2 + bw s + w0^2)), then the steady state in closed form."""
    w1 = 4.0 * math.tan(math.pi * lo_hz / fs_hz)
    w2 = 4.0 * math.tan(math.pi * hi_hz / fs_hz)
    bw, w02 = w2 - w1, w1 * w2
    den = 16.0 + 4.0 * bw + w02
    b0 = 4.0 * bw / den
    a1 = (2.0 * w02 - 32.0) / den
    a2 = (16.0 - 4.0 * bw + w02) / den
    # the direct form II transposed state that a constant unit input leaves unchanged: the
    # output is then the DC gain, 0 (b0 + b1 + b2 = 0), so z0 = y - b0 x = -b0 and
    # z1 = b2 x - a2 y = -b0. Exact; scipy's lfilter_zi reaches it through (c1 + c2) /
    # (1 + a1 + a2), which cancels for a narrow band at a high rate (1e-10 off at 0.1-0.5 Hz, 1 kHz)
    return (b0, 0.0, -b0, 1.0, a1, a2), (-b0, -b0)


# Not frozen, like control.types.ControllerStatus: built once per tick and only read after;
# a frozen dataclass's __init__ stores each field through object.__setattr__ (several times the
# cost of a slot store, bench/bench_control.py). Treat it as immutable.
@dataclass(slots=True)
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


class Guard:
    """The guard of one flight. ``rate_hz``: the control rate (sets the window in ticks and the
    band-pass design). Call :meth:`restart` when a law takes over, :meth:`update` every tick."""

    def __init__(self, cfg: GuardConfig, rate_hz: float) -> None:
        self.cfg = cfg
        self._enabled, self._swing_window_s, self._arm_delay_s = (
            cfg.enabled, cfg.swing_window_s, cfg.arm_delay_s)
        self.rate_hz = float(rate_hz)
        self.n = max(2, round(cfg.window_s * rate_hz))
        lo, hi = cfg.band_hz
        hi = min(hi, 0.45 * rate_hz)
        self._sos, self._zi = bandpass_design(lo, hi, self.rate_hz)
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
        n = self.n
        # six signals k: roll err, pitch err, p, q, p_sp - p, q_sp - q. Per signal the
        # band-pass biquad's state (direct form II transposed), the ring of its squared output
        # and the ring's sum; the rings of the saturation flag, of |err| beyond the tracking
        # limit (roll, pitch), and of the squared derivative of the band-passed roll/pitch
        # errors. Flat lists of floats, no object per signal (the guard runs every tick).
        self._z1 = [0.0] * 6
        self._z2 = [0.0] * 6
        self._sq_buf = [[0.0] * n for _ in range(6)]
        self._sq_sum = [0.0] * 6
        self._sat_buf = [0.0] * n
        self._sat_sum = 0.0
        self._beyond_buf = ([0.0] * n, [0.0] * n)
        self._beyond_sum = [0.0, 0.0]
        self._i = 0                           # ring index of the rings above
        self._dsq_buf = ([0.0] * n, [0.0] * n)
        self._dsq_sum = [0.0, 0.0]
        self._di = 0                          # ring index of the derivative rings (one behind)
        self._has_prev = False                # the previous tick's band-passed errors:
        self._prev0 = self._prev1 = 0.0       # valid once _has_prev
        # swings: per signal, the sign of the current half-cycle, its peak, and the end times
        # of the recent half-cycles whose peak was large (an oscillation, not a transient)
        self._sign = [0.0] * 6
        self._peak = [0.0] * 6
        self._swings: list[deque[float]] = [deque() for _ in range(6)]
        self._amp_scale = math.nan
        self._amp = (0.0,) * 6
        self._scaled = (0.0, 0.0, 0.0)
        self.tripped: GuardTrip | None = None

    def update(self, s: GuardSample, scale: float = 1.0) -> GuardTrip | None:
        """Feed one tick; the trip (once, then latched) or None. ``scale`` multiplies the
        oscillation limits (the supervisor passes ``excitation_factor`` while an output-stage
        excitation moves the vehicle on purpose)."""
        if self.tripped is not None or not self._enabled:
            return None
        e_roll, e_pitch, p, q = s.roll_err_rad, s.pitch_err_rad, s.p_rad_s, s.q_rad_s
        acc = e_roll + e_pitch + p + q
        if acc - acc != 0.0 and not (
            math.isfinite(e_roll) and math.isfinite(e_pitch) and math.isfinite(p)
            and math.isfinite(q)
        ):
            return None          # non-finite input is the interlocks' business (non_finite)
        ep = s.p_sp_rad_s - p
        eq = s.q_sp_rad_s - q
        # NaN (torque stage): 0
        ep = ep if ep - ep == 0.0 else 0.0
        eq = eq if eq - eq == 0.0 else 0.0
        if self._fresh:
            z1, z2 = self._z1, self._z2
            zi0, zi1 = self._zi
            for k, x in enumerate((e_roll, e_pitch, p, q, ep, eq)):
                z1[k], z2[k] = zi0 * x, zi1 * x
            self._fresh = False
        b0, b1, b2, _a0, a1, a2 = self._sos
        i = self._i
        # swings: a half-cycle counts when its peak reaches half the amplitude of a sinusoid
        # whose RMS is the limit (sqrt(2)/2 limit)
        if scale != self._amp_scale:
            a, r, e = (x * scale * _HALF_SQRT2 for x in (self._att_lim, self._rate_lim, self._rerr_lim))
            self._amp = (a, a, r, r, e, e)
            self._amp_scale = scale
            # the oscillation limits at this scale (_verdict, every tick)
            self._scaled = (self._att_lim * scale, self._rate_lim * scale, self._rerr_lim * scale)
        amp = self._amp
        horizon = s.t_s - self._swing_window_s
        t = s.t_s
        y0, y1 = _band_pass_signals(e_roll, e_pitch, p, q, ep, eq, b0, b1, a1, b2, a2, self._z1,
                                    self._z2, i, self._sq_buf, self._sq_sum, self._sign,
                                    self._peak, self._swings, amp, t, horizon)
        x = 1.0 if s.saturated else 0.0
        buf = self._sat_buf
        self._sat_sum += x - buf[i]
        buf[i] = x
        lim = self._track_lim
        bsum = self._beyond_sum
        x = 1.0 if abs(e_roll) > lim else 0.0
        buf = self._beyond_buf[0]
        bsum[0] += x - buf[i]
        buf[i] = x
        x = 1.0 if abs(e_pitch) > lim else 0.0
        buf = self._beyond_buf[1]
        bsum[1] += x - buf[i]
        buf[i] = x
        n = self.n
        self._i = i + 1 if i + 1 < n else 0
        # derivative of the band-passed attitude errors, for the dominant frequency
        if self._has_prev:
            r = self.rate_hz
            d0, d1 = (y0 - self._prev0) * r, (y1 - self._prev1) * r
            j = self._di
            dsum = self._dsq_sum
            buf = self._dsq_buf[0]
            x = d0 * d0
            dsum[0] += x - buf[j]
            buf[j] = x
            buf = self._dsq_buf[1]
            x = d1 * d1
            dsum[1] += x - buf[j]
            buf[j] = x
            self._di = j + 1 if j + 1 < n else 0
        self._prev0 = y0
        self._prev1 = y1
        self._has_prev = True
        if s.t_s - self.t0 < self._arm_delay_s:
            return None
        return self._verdict(s.t_s, scale)

    def _oscillating(self, k0: int, k1: int) -> int:
        return max(len(self._swings[k0]), len(self._swings[k1]))

    def _verdict(self, t: float, scale: float) -> GuardTrip | None:
        n, cfg = self.n, self.cfg
        sq = self._sq_sum
        sq0, sq1 = sq[0], sq[1]
        sat_frac = self._sat_sum / n
        # max(a, b, 0.0) as the builtin does it (the first of the largest; NaN as it compares)
        m = sq1 if sq1 > sq0 else sq0
        att_rms = math.sqrt((0.0 if 0.0 > m else m) / n)
        a, b = sq[2], sq[3]
        m = b if b > a else a
        rate_rms = math.sqrt((0.0 if 0.0 > m else m) / n)
        a, b = sq[4], sq[5]
        m = b if b > a else a
        rerr_rms = math.sqrt((0.0 if 0.0 > m else m) / n)
        b0, b1 = self._beyond_sum
        beyond = (b0 if b0 >= b1 else b1) / n
        pk = self.peaks
        if sat_frac > pk["saturation"]:
            pk["saturation"] = sat_frac
        if att_rms > pk["attitude_oscillation"]:
            pk["attitude_oscillation"] = att_rms
        if rate_rms > pk["rate_oscillation"]:
            pk["rate_oscillation"] = rate_rms
        if rerr_rms > pk["rate_error_oscillation"]:
            pk["rate_error_oscillation"] = rerr_rms
        if beyond > pk["tracking_error"]:
            pk["tracking_error"] = beyond
        att_lim, rate_lim, rerr_lim = self._scaled   # update() set them for this scale
        if not (
            sat_frac > cfg.saturation_fraction
            or att_rms > att_lim
            or rate_rms > rate_lim
            or rerr_rms > rerr_lim
            or beyond >= 1.0 - 1e-9
        ):
            return None      # no detector is beyond its limit (the every-tick case)
        window_s = n / self.rate_hz
        # dominant frequency of the larger attitude error: rms(y')/rms(y) = omega for a sinusoid
        k = 0 if sq0 >= sq1 else 1
        y2 = sq[k]
        freq = math.sqrt(max(self._dsq_sum[k], 0.0) / y2) / (2.0 * math.pi) if y2 > 0.0 else 0.0
        sat_s = self._sat_sum / self.rate_hz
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


# The per-signal step of Guard.update, written once and unrolled over the six signals (generated
# below, like state.fast_init: a loop over the signals cost a third of the update in its
# indexing and loop overhead, bench/bench_control.py). Per signal k: the band-pass biquad (direct
# form II transposed), its square into the window ring, the half-cycle tracking: a sign change
# ends one (kept if its peak reached amp[k]), the peak so far, the half-cycles older than the
# horizon dropped. Returns the band-passed roll and pitch errors.
_SIGNAL_STEP = """\
    x = x{k}
    y = b0 * x + z1[{k}]
    z1[{k}] = b1 * x - a1 * y + z2[{k}]
    z2[{k}] = b2 * x - a2 * y
{keep}    yy = y * y
    buf = sq_buf[{k}]
    sq_sum[{k}] += yy - buf[i]
    buf[i] = yy
    sign = 1.0 if y > 0.0 else -1.0
    if sign != signs[{k}]:
        if peaks[{k}] >= amp[{k}]:
            swings[{k}].append(t)
        signs[{k}] = sign
        peaks[{k}] = 0.0
    if y < 0.0:
        y = -y
    if y > peaks[{k}]:
        peaks[{k}] = y
    q = swings[{k}]
    while q and q[0] < horizon:
        q.popleft()
"""


def _make_band_pass_signals():
    src = ("def _band_pass_signals(x0, x1, x2, x3, x4, x5, b0, b1, a1, b2, a2, z1, z2, i, sq_buf,"
           " sq_sum, signs, peaks, swings, amp, t, horizon):\n"
           + "".join(_SIGNAL_STEP.format(k=k, keep=f"    y{k} = y\n" if k < 2 else "")
                     for k in range(6))
           + "    return y0, y1\n")
    env: dict = {}
    exec(src, env)  # noqa: S102
    return env["_band_pass_signals"]


_band_pass_signals = _make_band_pass_signals()
