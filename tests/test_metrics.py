import math

import numpy as np
import pytest

from antx_offboard.metrics import filtfilt2, lowpass2_design, percentile, smooth, tracking_metrics


def test_percentile_matches_numpy():
    xs = list(np.random.default_rng(1).exponential(size=1001))
    for p in (0, 50, 90, 99, 100):
        assert percentile(xs, p) == pytest.approx(np.percentile(xs, p))
    assert math.isnan(percentile([], 50))


def test_first_order_step_has_no_overshoot_and_known_rise_time():
    # y = A (1 - exp(-t/tau)): 10-90 % rise time = tau ln 9 (hand calculation)
    tau, A = 0.5, 0.5
    t = np.arange(0, 5, 0.001)
    cmd = np.full_like(t, A)
    cmd[0] = 0.0
    y = A * (1 - np.exp(-t / tau))
    m = tracking_metrics(t, cmd, y, y)
    assert m.overshoot_pct == pytest.approx(0.0, abs=1e-9)
    assert m.rise_time_s == pytest.approx(tau * math.log(9), abs=0.002)
    assert m.rms_error == 0.0


def test_second_order_overshoot_matches_formula():
    # underdamped step: overshoot = exp(-zeta pi / sqrt(1 - zeta^2))
    zeta, wn, A = 0.5, 4.0, 0.5
    t = np.arange(0, 6, 0.0005)
    wd = wn * math.sqrt(1 - zeta**2)
    y = A * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t)))
    cmd = np.full_like(t, A)
    cmd[0] = 0.0
    m = tracking_metrics(t, cmd, cmd, y)
    assert m.overshoot_pct == pytest.approx(100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)), rel=1e-3)


def test_smoothing_removes_noise_peaks_but_keeps_the_response():
    # GIVEN a first-order response (no overshoot) plus 0.01 white noise at 250 Hz
    rng = np.random.default_rng(3)
    t = np.arange(0, 6, 0.004)
    cmd = np.where(t > 0.5, 0.5, 0.0)
    y = np.where(t > 0.5, 0.5 * (1 - np.exp(-(t - 0.5) / 0.4)), 0.0)
    noisy = y + rng.normal(0, 0.01, t.size)
    raw = tracking_metrics(t, cmd, y, noisy)
    smoothed = tracking_metrics(t, cmd, y, noisy, smooth_hz=2.0)
    # THEN the raw figure reports the noise (3-sigma ~ 6 %), the smoothed one the true ~0 %
    assert raw.overshoot_pct > 3.0
    assert smoothed.overshoot_pct < 1.0
    assert smoothed.rise_time_s == pytest.approx(0.4 * math.log(9), abs=0.03)


@pytest.mark.parametrize(("fc", "fs"), [(2.0, 250.0), (2.0, 100.0), (2.0, 1000.0), (10.0, 250.0), (45.0, 100.0)])
def test_the_hand_written_butterworth_is_scipys(fc, fs):
    # the smoothing's low-pass and zero-phase filter are written out (no scipy.signal import in
    # a flight): the same coefficients as scipy.signal.butter, the same output as filtfilt
    from scipy import signal

    b, a = signal.butter(2, fc, fs=fs)
    bh, ah = lowpass2_design(fc, fs)
    np.testing.assert_allclose(bh, b, rtol=1e-14)
    np.testing.assert_allclose(ah, a, rtol=1e-14, atol=1e-15)
    rng = np.random.default_rng(7)
    for n in (3000, 200, 17, 10):             # 10: padlen n - 1, as smooth() cuts it
        x = 3.0 + np.cumsum(rng.normal(size=n))   # a random walk off zero: the edges matter
        pad = min(9, n - 1)
        ref = signal.filtfilt(b, a, x, padlen=pad)
        got = filtfilt2(bh, ah, list(x), pad)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-11 * np.max(np.abs(ref)))
    assert filtfilt2(bh, ah, [1.0, 2.0, 4.0], 0) == pytest.approx(signal.filtfilt(b, a, [1.0, 2.0, 4.0], padlen=0))
    with pytest.raises(ValueError, match="padlen"):
        filtfilt2(bh, ah, [1.0, 2.0], 2)


def test_smooth_is_scipys_butterworth_filtfilt_at_the_median_interval():
    from scipy import signal

    rng = np.random.default_rng(11)
    t = np.cumsum(np.full(1500, 0.004) + rng.normal(0, 1e-5, 1500))   # tick jitter
    y = np.sin(2 * np.pi * 0.3 * t) + rng.normal(0, 0.05, t.size)
    b, a = signal.butter(2, 2.0, fs=1.0 / float(np.median(np.diff(t))))
    np.testing.assert_allclose(smooth(t, y, 2.0), signal.filtfilt(b, a, y, padlen=9), rtol=0, atol=1e-12)
