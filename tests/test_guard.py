"""The loss-of-control guard (antx_offboard.safety.guard): each detector just below and just
above its limit, the reported frequency, and quiet on what the catalogue flies. The band-pass
gain is computed independently with scipy.signal.freqz."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from antx_offboard.config import GuardConfig
from antx_offboard.safety.guard import Guard, GuardSample, bandpass_design

RATE = 250.0


def _feed(g: Guard, seconds: float, fn) -> tuple[float | None, object]:
    n = round(seconds * RATE)
    for i in range(n):
        t = i / RATE
        trip = g.update(fn(t))
        if trip is not None:
            return t, trip
    return None, None


def _band_gain(f_hz: float, cfg: GuardConfig) -> float:
    sos = signal.butter(1, cfg.band_hz, btype="bandpass", fs=RATE, output="sos")
    _w, h = signal.sosfreqz(sos, worN=[f_hz], fs=RATE)
    return float(abs(h[0]))


def _sine_err(amp_rad: float, f_hz: float):
    w = 2 * math.pi * f_hz
    return lambda t: GuardSample(t, 0.0, 0.0, amp_rad * math.sin(w * t), 0.0, False)


def test_zero_case_never_trips():
    g = Guard(GuardConfig(), RATE)
    assert _feed(g, 5.0, lambda t: GuardSample(t, 0.0, 0.0, 0.0, 0.0, False)) == (None, None)


@pytest.mark.parametrize("factor, trips", [(0.9, False), (1.1, True)])
def test_attitude_oscillation_at_its_limit(factor, trips):
    cfg = GuardConfig(saturation_fraction=1.0, tracking_error_deg=90.0)
    f = 5.0   # two cycles per 0.4 s window
    # a sinusoid of amplitude A comes out of the band-pass with RMS |H(f)| A / sqrt(2)
    amp = factor * math.radians(cfg.attitude_oscillation_deg) * math.sqrt(2) / _band_gain(f, cfg)
    _t, trip = _feed(Guard(cfg, RATE), 3.0, _sine_err(amp, f))
    assert (trip is not None) == trips
    if trips:
        assert trip.kind == "attitude_oscillation"
        assert trip.oscillation_hz == pytest.approx(f, rel=0.1)
        assert f"oscillating at {f:.1f} Hz" in trip.message or "oscillating at" in trip.message


@pytest.mark.parametrize("factor, trips", [(0.9, False), (1.1, True)])
def test_rate_oscillation_at_its_limit(factor, trips):
    cfg = GuardConfig(saturation_fraction=1.0, attitude_oscillation_deg=90.0, tracking_error_deg=90.0)
    f = 2.5   # a whole number of cycles per 0.4 s window: its RMS is the steady-state one
    amp = factor * math.radians(cfg.rate_oscillation_deg_s) * math.sqrt(2) / _band_gain(f, cfg)
    w = 2 * math.pi * f
    _t, trip = _feed(Guard(cfg, RATE), 3.0, lambda t: GuardSample(t, 0.0, amp * math.sin(w * t), 0.0, 0.0, False))
    assert (trip is not None) == trips
    if trips:
        assert trip.kind == "rate_oscillation"


@pytest.mark.parametrize("factor, trips", [(0.8, False), (1.2, True)])
def test_saturation_fraction(factor, trips):
    cfg = GuardConfig()
    period = cfg.window_s     # saturated for factor * saturation_fraction of every window
    duty = factor * cfg.saturation_fraction
    _t, trip = _feed(Guard(cfg, RATE), 3.0,
                    lambda t: GuardSample(t, 0.0, 0.0, 0.0, 0.0, (t % period) < duty * period - 1e-9))
    assert (trip is not None) == trips
    if trips:
        assert trip.kind == "saturation" and "rate setpoint saturated" in trip.message


def test_saturation_trips_within_the_window_fraction_after_onset():
    cfg = GuardConfig()
    t, _trip = _feed(Guard(cfg, RATE), 2.0, lambda t: GuardSample(t, 0.0, 0.0, 0.0, 0.0, t >= 1.0))
    # more than half of a 0.4 s window saturated: 0.2 s after onset (plus one tick)
    assert t == pytest.approx(1.0 + cfg.window_s * cfg.saturation_fraction, abs=2 / RATE)


@pytest.mark.parametrize("err_deg, trips", [(14.0, False), (16.0, True)])
def test_tracking_error(err_deg, trips):
    cfg = GuardConfig()
    _t, trip = _feed(Guard(cfg, RATE), 2.0, lambda t: GuardSample(t, 0.0, 0.0, 0.0, math.radians(err_deg), False))
    assert (trip is not None) == trips
    if trips:
        assert trip.kind == "tracking_error"


def test_slow_sweep_attitude_excursion_is_outside_the_band():
    # the low end of long_sweep: +-8 deg at 0.5 Hz (a large sweep response) does not trip
    cfg = GuardConfig()
    assert _feed(Guard(cfg, RATE), 6.0, _sine_err(math.radians(8.0), 0.5)) == (None, None)
    assert _band_gain(0.5, cfg) < 0.5


def test_noise_does_not_trip():
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, 1.0, size=(round(10 * RATE), 4))
    g = Guard(GuardConfig(), RATE)
    for i, (a, b, c, d) in enumerate(noise):
        # 0.5 deg attitude error noise, 5 deg/s rate noise
        s = GuardSample(i / RATE, math.radians(5) * c, math.radians(5) * d, math.radians(0.5) * a,
                        math.radians(0.5) * b, False)
        assert g.update(s) is None


def test_arm_delay_and_restart():
    cfg = GuardConfig(arm_delay_s=0.5)
    g = Guard(cfg, RATE)
    g.restart(0.0)
    t, trip = _feed(g, 2.0, lambda t: GuardSample(t, 0.0, 0.0, 0.0, 0.0, True))
    assert t == pytest.approx(0.5, abs=2 / RATE)
    # latched until a restart
    assert g.update(GuardSample(2.0, 0.0, 0.0, 0.0, 0.0, True)) is None and g.tripped is trip
    g.restart(3.0)
    assert g.tripped is None


def test_disabled_guard_is_silent():
    g = Guard(replace(GuardConfig(), enabled=False), RATE)
    assert _feed(g, 2.0, lambda t: GuardSample(t, 0.0, 0.0, 0.0, 0.0, True)) == (None, None)


def test_non_finite_samples_are_left_to_the_interlocks():
    g = Guard(GuardConfig(), RATE)
    assert g.update(GuardSample(0.0, math.nan, 0.0, 0.0, 0.0, True)) is None


@pytest.mark.parametrize("fs", [50.0, 100.0, 250.0, 400.0, 500.0, 1000.0])
@pytest.mark.parametrize("band", [(0.1, 0.5), (1.0, 8.0), (2.0, 12.0), (0.5, 22.0), (5.0, 40.0)])
def test_the_band_pass_design_is_scipys(fs, band):
    # the hand-written closed form against scipy.signal.butter / sosfilt_zi themselves, over
    # the bands the config admits (0.1..40 Hz, high end capped at 0.45 fs as the guard does)
    lo, hi = band[0], min(band[1], 0.45 * fs)
    sos, zi = bandpass_design(lo, hi, fs)
    ref = signal.butter(1, [lo, hi], btype="bandpass", fs=fs, output="sos")
    ref_zi = signal.sosfilt_zi(ref)[0]
    np.testing.assert_allclose(sos, ref[0], rtol=1e-13, atol=1e-15)
    # the steady state: exact here, scipy's own within its cancellation (1 + a1 + a2 is small
    # for a narrow band at a high rate); and by definition, a unit input from zi leaves it
    # unchanged with zero output (the band-pass's DC gain), run through scipy.signal.sosfilt
    np.testing.assert_allclose(zi, ref_zi, rtol=1e-9, atol=1e-14)
    y, zf = signal.sosfilt(np.array([sos]), np.ones(50), zi=np.array([zi]))
    np.testing.assert_allclose(y, 0.0, atol=1e-15)
    np.testing.assert_allclose(zf[0], zi, rtol=1e-13, atol=1e-16)
    # and it is what the guard filters with (its state starts at zi for a unit input)
    g = Guard(replace(GuardConfig(), band_hz=[lo, band[1]]), fs)
    assert g._sos == sos and g._zi == zi
