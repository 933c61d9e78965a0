"""Tracking and timing metrics (pure): doublet response figures and percentile statistics."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from .geometry import wrap_pi

__all__ = ["TrackingMetrics", "axis_samples", "filtfilt2", "lowpass2_design", "percentile", "smooth", "tracking_metrics"]


def percentile(values: Sequence[float], pct: float) -> float:
    """Linear-interpolated percentile (numpy's default method), NaN when empty."""
    if not values:
        return math.nan
    xs = sorted(values)
    k = (len(xs) - 1) * pct / 100.0
    lo, hi = math.floor(k), math.ceil(k)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


@dataclass(frozen=True)
class TrackingMetrics:
    rms_error: float        # RMS of (filtered command - measured) over the excitation and recovery
    overshoot_pct: float    # largest excursion past a commanded level, % of the doublet amplitude
    rise_time_s: float      # 10 % -> 90 % of the first step

    def as_dict(self) -> dict[str, float]:
        return {"rms_error": self.rms_error, "overshoot_pct": self.overshoot_pct, "rise_time_s": self.rise_time_s}


def lowpass2_design(cutoff_hz: float, fs_hz: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """``(b, a)`` of the second-order Butterworth low-pass: what ``scipy.signal.butter(2,
    cutoff_hz, fs=fs_hz)`` gives (within a few ulp; tests/test_metrics.py checks it).

    Written out by hand on purpose, like ``safety.guard.bandpass_design``: importing
    scipy.signal for a biquad was 1.0-1.5 s of CPU at the end of every doublet flight here
    (several seconds on a companion computer). The same steps as scipy: the cut-off pre-warped,
    ``K = tan(pi fc / fs)``, and ``1 / (s^2 + sqrt(2) s + 1)`` through the bilinear transform.
    """
    k = math.tan(math.pi * cutoff_hz / fs_hz)
    k2, sk = k * k, math.sqrt(2.0) * k
    d = 1.0 + sk + k2
    g = k2 / d
    return (g, 2.0 * g, g), (1.0, 2.0 * (k2 - 1.0) / d, (1.0 - sk + k2) / d)


def _biquad(b: tuple[float, float, float], a: tuple[float, float, float], x: list[float],
            z0: float, z1: float) -> list[float]:
    """``scipy.signal.lfilter(b, a, x, zi=(z0, z1))[0]`` for a biquad (direct form II
    transposed, ``a[0] = 1``)."""
    b0, b1, b2 = b
    _, a1, a2 = a
    out = []
    for v in x:
        y = b0 * v + z0
        z0 = b1 * v - a1 * y + z1
        z1 = b2 * v - a2 * y
        out.append(y)
    return out


def filtfilt2(b: tuple[float, float, float], a: tuple[float, float, float], x: Sequence[float],
              padlen: int) -> list[float]:
    """``scipy.signal.filtfilt(b, a, x, padlen=padlen)`` for a biquad (``padtype="odd"``,
    ``method="pad"``): odd extension by ``padlen`` samples at each end, forward and backward
    passes each started at the step steady state of their first sample (``lfilter_zi``).
    Hand-written for the reason of ``lowpass2_design``; checked against scipy in the tests."""
    xs = [float(v) for v in x]
    n = len(xs)
    if not 0 <= padlen < n:
        raise ValueError(f"padlen must be in [0, {n - 1}], got {padlen}")
    x0, xn = xs[0], xs[-1]
    ext = [2.0 * x0 - xs[i] for i in range(padlen, 0, -1)] + xs + \
          [2.0 * xn - xs[n - 2 - i] for i in range(padlen)]
    # lfilter_zi: the state a constant unit input leaves unchanged (output: the DC gain)
    gain = (b[0] + b[1] + b[2]) / (1.0 + a[1] + a[2])
    zi1 = b[2] - a[2] * gain
    zi0 = b[1] - a[1] * gain + zi1
    fwd = _biquad(b, a, ext, zi0 * ext[0], zi1 * ext[0])
    fwd.reverse()
    back = _biquad(b, a, fwd, zi0 * fwd[0], zi1 * fwd[0])
    back.reverse()
    return back[padlen:len(back) - padlen]


def smooth(t: Sequence[float], y: Sequence[float], cutoff_hz: float = 2.0) -> list[float]:
    """Zero-phase low-pass of a sampled response (2nd-order Butterworth, filtfilt).

    Sensor noise is not overshoot: a 1-sigma 0.01 m/s velocity noise alone puts 3-sigma peaks
    at 6 % of a 0.5 m/s doublet. The default 2 Hz cut-off is four times the velocity loop's
    closed-loop bandwidth (about 0.5 Hz), so the response itself passes unchanged.
    Samples are taken as uniform at their median interval (the control ticks are).
    """
    import numpy as np

    n = len(y)
    if n < 16:
        return list(y)
    dt = float(np.median(np.diff(np.asarray(t, dtype=float))))
    if not dt > 0 or cutoff_hz >= 0.5 / dt:
        return list(y)
    b, a = lowpass2_design(cutoff_hz, 1.0 / dt)
    return filtfilt2(b, a, y, padlen=min(3 * max(len(a), len(b)), n - 1))


def tracking_metrics(t: Sequence[float], command: Sequence[float], filtered: Sequence[float],
                     measured: Sequence[float], smooth_hz: float | None = None) -> TrackingMetrics:
    """Figures of a reference doublet (or any piecewise-constant reference) response.

    ``command`` is the raw piecewise-constant reference, ``filtered`` the command filter's
    output the loop is asked to follow, ``measured`` the response, all sampled at ``t``.
    Overshoot: for each constant segment with a non-zero level after a step, how far the
    response goes past that level (in the step's direction) before the next step, relative to
    the amplitude (largest |command|); the first step's 10-90 % rise time. With ``smooth_hz``
    the overshoot and rise time are read off ``smooth(t, measured, smooth_hz)`` (the RMS error
    always uses the raw samples).
    """
    n = len(t)
    if n == 0 or not (len(command) == len(filtered) == len(measured) == n):
        return TrackingMetrics(math.nan, math.nan, math.nan)
    err2 = [(f - m) ** 2 for f, m in zip(filtered, measured)]
    rms = math.sqrt(sum(err2) / n)
    amp = max(abs(c) for c in command)
    if amp == 0.0:
        return TrackingMetrics(rms, 0.0, math.nan)
    if smooth_hz is not None:
        measured = smooth(t, measured, smooth_hz)
    # segments of constant command
    seg_starts = [0] + [i for i in range(1, n) if command[i] != command[i - 1]] + [n]
    overshoot = 0.0
    for a, b in zip(seg_starts[:-1], seg_starts[1:]):
        level = command[a]
        prev = command[a - 1] if a > 0 else 0.0
        step = level - prev
        if step == 0.0:
            continue
        sign = 1.0 if step > 0 else -1.0
        past = max(sign * (measured[i] - level) for i in range(a, b))
        overshoot = max(overshoot, past / amp)
    rise = math.nan
    first = next((i for i in range(1, n) if command[i] != command[i - 1]), None)
    if first is not None:
        y0, y1 = measured[first - 1] if first > 0 else 0.0, command[first]
        span = y1 - y0
        t10 = t90 = None
        for i in range(first, n):
            frac = (measured[i] - y0) / span if span else 0.0
            if t10 is None and frac >= 0.1:
                t10 = t[i]
            if frac >= 0.9:
                t90 = t[i]
                break
            if i + 1 < n and command[i + 1] != command[first]:
                break
        if t10 is not None and t90 is not None:
            rise = t90 - t10
    return TrackingMetrics(rms, 100.0 * overshoot, rise)


def axis_samples(channel: str, ref: Any, reference: Mapping[str, float], vs: Any,
                 hold_yaw_rad: float) -> tuple[float, float, float]:
    """(command, filtered command, measured) of a reference doublet's axis at one tick.

    ``ref``: the experiment's Reference; ``reference``: the law's ``/reference`` record
    (``u_f_m_s``, ``yaw_f_rad``, ...); ``vs``: the VehicleState; yaw relative to the hold yaw.
    """
    u, v, w = vs.body_velocity
    if channel == "u":
        return ref.u_m_s, reference["u_f_m_s"], u
    if channel == "v":
        return ref.v_m_s, reference["v_f_m_s"], v
    if channel == "w":
        return ref.w_m_s, reference["w_f_m_s"], w
    return (ref.yaw_offset_rad, wrap_pi(reference["yaw_f_rad"] - hold_yaw_rad), wrap_pi(vs.yaw_rad - hold_yaw_rad))
