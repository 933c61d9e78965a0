"""Excitation signals: frequency laws, fades, amplitude, PRBS period/spectrum, multistep timing.

Reference numbers come from scipy.signal (chirp, max_len_seq, hilbert, welch), from hand
formulas written out here, or from an FFT of the sampled signal, never from the signal code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal as ss
from scipy.optimize import brentq

from antx_offboard.excitation import (
    SIGNAL_TYPES,
    Doublet,
    LinearSweep,
    LogSweep,
    Multistep3211,
    Prbs,
    QuadraticSweep,
    SignalParameterError,
    make_signal,
)
from antx_offboard.excitation.prbs import max_len_seq

F0, F1, T = 0.5, 15.0, 80.0
FS = 1000.0  # sampling for the sampled-signal checks [Hz]

SWEEPS = [
    (QuadraticSweep, "quadratic", {}),
    (QuadraticSweep, "quadratic", {"vertex_zero": False}),
    (LinearSweep, "linear", {}),
    (LogSweep, "logarithmic", {}),
]


def hand_frequency(method: str, t: np.ndarray, vertex_zero: bool = True) -> np.ndarray:
    """The designed laws written out by hand [Hz]."""
    if method == "linear":
        return F0 + (F1 - F0) * t / T
    if method == "quadratic":
        if vertex_zero:
            return F0 + (F1 - F0) * (t / T) ** 2
        return F1 - (F1 - F0) * ((T - t) / T) ** 2
    return F0 * (F1 / F0) ** (t / T)


def hand_taper(t: np.ndarray, dur: float, tin: float, tout: float) -> np.ndarray:
    w = np.ones_like(t)
    if tin:
        w = np.where(t < tin, np.sin(np.pi * t / (2 * tin)) ** 2, w)
    if tout:
        w = np.where(t > dur - tout, np.sin(np.pi * (dur - t) / (2 * tout)) ** 2, w)
    return np.where((t < 0) | (t > dur), 0.0, w)


# --------------------------------------------------------------------------- sweeps


@pytest.mark.parametrize("cls, method, extra", SWEEPS)
@pytest.mark.parametrize("fades", [(0.0, 0.0), (3.0, 2.0)])
def test_sweep_equals_scipy_chirp_times_raised_cosine(cls, method, extra, fades):
    tin, tout = fades
    sig = cls(F0, F1, T, amplitude=0.7, fade_in_s=tin, fade_out_s=tout, **extra)
    t = np.arange(0.0, T, 1.0 / FS)
    expected = 0.7 * hand_taper(t, T, tin, tout) * ss.chirp(
        t, F0, T, F1, method=method, phi=-90, vertex_zero=extra.get("vertex_zero", True))
    assert_allclose(sig.samples(t), expected, atol=1e-9)
    # scalar (per-tick) path: same numbers
    ts = t[::251]
    assert_allclose([sig(float(x)) for x in ts], expected[::251], atol=1e-9)


@pytest.mark.parametrize("cls, method, extra", SWEEPS)
def test_sweep_instantaneous_frequency_is_the_designed_law(cls, method, extra):
    sig = cls(F0, F1, T, **extra)
    t = np.linspace(0.0, T, 2001)
    law = hand_frequency(method, t, extra.get("vertex_zero", True))
    assert_allclose(sig.frequencies_hz(t), law, rtol=1e-12)
    assert_allclose([sig.frequency_hz(float(x)) for x in t[::50]], law[::50], rtol=1e-12)
    assert sig.frequency_hz(0.0) == pytest.approx(F0) and sig.frequency_hz(T) == pytest.approx(F1)
    assert sig.band_hz == (F0, F1)
    # and it is the derivative of the scipy chirp phase: d/dt of scipy's phase / 2 pi
    dt = 1e-5
    tm = t[1:-1]
    ph = lambda x: ss._waveforms._chirp_phase(x, F0, T, F1, method, extra.get("vertex_zero", True))  # noqa: E731
    assert_allclose((ph(tm + dt) - ph(tm - dt)) / (2 * dt) / (2 * np.pi), law[1:-1], rtol=1e-6)


@pytest.mark.parametrize("cls, method, extra", SWEEPS)
def test_sampled_sweep_frequency_by_hilbert_and_zero_crossings(cls, method, extra):
    sig = cls(F0, F1, T, fade_in_s=3.0, fade_out_s=2.0, **extra)
    t = np.arange(0.0, T, 1.0 / FS)
    x = sig.samples(t)
    law = hand_frequency(method, t, extra.get("vertex_zero", True))

    # Hilbert transform: instantaneous frequency of the analytic signal
    phase = np.unwrap(np.angle(ss.hilbert(x)))
    f_inst = np.gradient(phase, 1.0 / FS) / (2 * np.pi)
    mid = (t > 5.0) & (t < T - 5.0)
    # smooth over 0.2 s to remove the Hilbert ripple
    k = int(0.2 * FS)
    f_s = np.convolve(f_inst, np.ones(k) / k, mode="same")
    assert_allclose(f_s[mid], law[mid], rtol=0.02, atol=0.02)

    # zero crossings: half-period between successive crossings
    s = np.signbit(x[:-1]) != np.signbit(x[1:])
    idx = np.nonzero(s & (np.abs(x[:-1]) + np.abs(x[1:]) > 0))[0]
    tc = t[idx] - x[idx] * (t[idx + 1] - t[idx]) / (x[idx + 1] - x[idx])
    f_zc = 1.0 / (2.0 * np.diff(tc))
    tm = 0.5 * (tc[1:] + tc[:-1])
    law_m = hand_frequency(method, tm, extra.get("vertex_zero", True))
    assert_allclose(f_zc, law_m, rtol=0.02)
    # extrapolated to the ends, the measured frequency starts at f0 and ends at f1
    f_start = np.polyval(np.polyfit(tm[:4], f_zc[:4], 2), 0.0)
    f_end = np.polyval(np.polyfit(tm[-40:], f_zc[-40:], 2), T)
    assert f_start == pytest.approx(F0, rel=0.03) and f_end == pytest.approx(F1, rel=0.03)
    assert np.all(np.diff(f_zc) > -0.01 * F1)  # goes up from f0 to f1


@pytest.mark.parametrize("cls, method, extra", SWEEPS)
def test_sweep_fades_and_amplitude(cls, method, extra):
    a, tin, tout = 0.015, 4.0, 3.0
    sig = cls(F0, F1, T, amplitude=a, fade_in_s=tin, fade_out_s=tout, **extra)
    assert sig.amplitude == a and sig.duration_s == T
    assert sig(0.0) == 0.0 and abs(sig(T)) < 1e-15
    assert sig(-1.0) == 0.0 and sig(T + 1.0) == 0.0
    t = np.arange(0.0, T, 1.0 / FS)
    x = sig.samples(t)
    # never above the designed envelope; 0 at the ends, full amplitude between the fades
    assert np.all(np.abs(x) <= a * hand_taper(t, T, tin, tout) + 1e-12)
    assert np.max(np.abs(x[t < 0.05])) < 1e-3 * a
    assert np.max(np.abs(x[t > T - 0.05])) < 1e-3 * a
    mid = (t > tin) & (t < T - tout)
    assert np.max(np.abs(x[mid])) == pytest.approx(a, rel=1e-3)
    env = np.abs(ss.hilbert(x))
    inner = (t > tin + 2) & (t < T - tout - 2)
    assert_allclose(env[inner], a, rtol=0.03)
    # where the carrier is near a peak, the signal is the taper: 1/2 half-way through the fade-in
    carrier = np.cos(ss._waveforms._chirp_phase(t, F0, T, F1, method, extra.get("vertex_zero", True)) - np.pi / 2)
    peak = np.abs(carrier) > 0.999
    assert_allclose(x[peak] / (a * carrier[peak]), hand_taper(t[peak], T, tin, tout), atol=1e-9)
    # amplitude is linear
    assert_allclose(sig.with_amplitude(2 * a).samples(t), 2 * x, atol=1e-15)


def test_sweep_parameter_checks_name_the_field():
    cases = [
        (dict(f_start_hz=0.0, f_end_hz=15.0, duration_s=60.0), "f_start_hz"),
        (dict(f_start_hz=0.5, f_end_hz=-1.0, duration_s=60.0), "f_end_hz"),
        (dict(f_start_hz=0.5, f_end_hz=0.5, duration_s=60.0), "f_end_hz"),
        (dict(f_start_hz=0.5, f_end_hz=15.0, duration_s=0.0), "duration_s"),
        (dict(f_start_hz=0.5, f_end_hz=15.0, duration_s=10.0, fade_in_s=6, fade_out_s=5), "fade_out_s"),
        (dict(f_start_hz=0.5, f_end_hz=15.0, duration_s=10.0, fade_in_s=-1), "fade_in_s"),
        (dict(f_start_hz=0.5, f_end_hz=15.0, duration_s=10.0, amplitude=float("nan")), "amplitude"),
        (dict(f_start_hz="a", f_end_hz=15.0, duration_s=10.0), "f_start_hz"),
    ]
    for kw, field in cases:
        with pytest.raises(SignalParameterError) as exc:
            QuadraticSweep(**kw)
        assert exc.value.field == field, kw


# --------------------------------------------------------------------------- PRBS


@pytest.mark.parametrize("order", range(2, 17))
def test_max_len_seq_is_scipys_bit_for_bit(order):
    assert max_len_seq(order) == ss.max_len_seq(order)[0].tolist()
    # and a maximum-length sequence: 2^n - 1 bits, 2^(n-1) ones, every nonzero n-bit window once
    bits = max_len_seq(order)
    n = len(bits)
    assert n == 2**order - 1 and sum(bits) == 2 ** (order - 1)
    twice = bits * 2                  # the windows wrap around the period
    windows = {tuple(twice[i:i + order]) for i in range(n)}
    assert len(windows) == n and (0,) * order not in windows


def test_prbs_is_the_max_len_seq_with_bit_time_and_period():
    order, bit, periods, a = 7, 0.05, 3, 0.04
    sig = Prbs(order, bit, periods, amplitude=a)
    n = 2**order - 1
    assert sig.length == n == 127
    assert sig.period_s == pytest.approx(n * bit) and sig.duration_s == pytest.approx(periods * n * bit)
    bits = ss.max_len_seq(order)[0]
    # sample in the middle of every bit of every period, scalar and vectorised
    tk = (np.arange(periods * n) + 0.5) * bit
    expected = np.tile(a * (2.0 * bits - 1.0), periods)
    assert_allclose(sig.samples(tk), expected, rtol=0, atol=0)
    assert [sig(float(x)) for x in tk] == list(expected)
    # exact bit boundaries belong to the new bit, floating point or not
    tb = np.arange(periods * n) * bit
    assert_allclose(sig.samples(tb), expected, atol=0)
    assert [sig(float(x)) for x in tb] == list(expected)
    # only +-A; zero outside
    t = np.arange(0.0, sig.duration_s, bit / 7)
    assert set(np.unique(sig.samples(t))) == {-a, a}
    assert sig(-1e-3) == 0.0 and sig(sig.duration_s) == 0.0 and sig(sig.duration_s + 1) == 0.0


def test_prbs_period_by_autocorrelation():
    order, bit = 6, 0.1
    sig = Prbs(order, bit, periods=4)
    n = 2**order - 1
    per_bit = 8
    t = (np.arange(4 * n * per_bit) + 0.5) * (bit / per_bit)
    x = sig.samples(t)
    # periodic with P = (2^n - 1) bit_time
    shift = n * per_bit
    assert_allclose(x[shift:], x[:-shift], atol=0)
    # and with no shorter period: circular autocorrelation of one period (MLS: N at lag 0,
    # -1 at every other whole-bit lag)
    seq = x[:shift:per_bit]
    r = np.array([np.dot(seq, np.roll(seq, k)) for k in range(n)])
    assert r[0] == n and np.all(r[1:] == -1)


def test_prbs_spectrum_is_flat_to_0p4_over_bit_time():
    order, bit, periods = 7, 0.05, 24
    a = 0.04
    sig = Prbs(order, bit, periods, amplitude=a)
    fs = 10.0 / bit
    t = np.arange(0.0, sig.duration_s, 1.0 / fs)
    x = sig.samples(t)
    nper = int(round(sig.period_s * fs))
    # boxcar window over exactly one period: each bin is one spectral line of the MLS
    f, pxx = ss.welch(x, fs=fs, window="boxcar", nperseg=nper, noverlap=0, detrend=False)
    lo, hi = sig.band_hz
    assert lo == pytest.approx(1.0 / (127 * bit)) and hi == pytest.approx(1.0 / (2.5 * bit))
    band = (f >= 2 * lo) & (f <= hi)
    # one-sided PSD of a random +-A binary signal of bit time Tb: 2 A^2 Tb sinc^2(f Tb)
    theory = 2 * a**2 * bit * np.sinc(f * bit) ** 2
    ratio_db = 10 * np.log10(pxx[band] / theory[band])
    assert np.all(np.abs(ratio_db) < 0.5), ratio_db.round(2)
    # flat-ish: within 3 dB across the designed band (sinc^2(0.4) = -2.4 dB at the top)
    in_band_db = 10 * np.log10(pxx[band] / np.max(pxx[band]))
    assert in_band_db.min() > -3.0
    # first null at 1 / bit_time
    null = np.argmin(np.abs(f - 1.0 / bit))
    assert pxx[null] < 1e-3 * np.max(pxx[band])


def test_prbs_parameter_checks():
    for kw, field in [
        (dict(order=1, bit_s=0.1), "order"),
        (dict(order=7.5, bit_s=0.1), "order"),
        (dict(order=7, bit_s=0.0), "bit_s"),
        (dict(order=7, bit_s=0.1, periods=0), "periods"),
    ]:
        with pytest.raises(SignalParameterError) as exc:
            Prbs(**kw)
        assert exc.value.field == field


# --------------------------------------------------------------------------- multistep


def test_doublet_timing_area_and_amplitude():
    a, tp = 0.5, 3.0
    sig = Doublet(tp, amplitude=a)
    assert sig.duration_s == 6.0 and sig.switch_times_s == (0.0, 3.0, 6.0)
    for t, v in [(-0.01, 0), (0.0, a), (2.999, a), (3.0, -a), (5.999, -a), (6.0, 0.0), (9.0, 0.0)]:
        assert sig(t) == v, t
        assert sig.samples(np.array([t]))[0] == v, t
    dt = 1e-4
    x = sig.samples(np.arange(0.0, 8.0, dt) + dt / 2)  # midpoint rule
    assert np.sum(x) * dt == pytest.approx(0.0, abs=1e-9)
    assert np.sum(np.abs(x)) * dt == pytest.approx(2 * a * tp, rel=1e-9)
    assert np.sum(x[: int(3.0 / dt)]) * dt == pytest.approx(a * tp, rel=1e-9)


def test_3211_timing_and_areas():
    a, tp = 0.2, 0.5
    sig = Multistep3211(tp, amplitude=a)
    assert sig.duration_s == pytest.approx(7 * tp)
    assert_allclose(sig.switch_times_s, [0, 3 * tp, 5 * tp, 6 * tp, 7 * tp])
    # value in the middle of each pulse, by hand: + 3T, - 2T, + T, - T
    for t, v in [(1.5 * tp, a), (4 * tp, -a), (5.5 * tp, a), (6.5 * tp, -a), (7 * tp, 0.0),
                 (3 * tp, -a), (5 * tp, a), (6 * tp, -a), (0.0, a)]:
        assert sig(t) == v and sig.samples(np.array([t]))[0] == v, t
    dt = 1e-4
    x = sig.samples(np.arange(0.0, 4.0, dt) + dt / 2)
    assert np.sum(x) * dt == pytest.approx(a * tp * (3 - 2 + 1 - 1), rel=1e-9)
    assert np.sum(np.abs(x)) * dt == pytest.approx(7 * a * tp, rel=1e-9)


def _fft_energy(sig, fs=200.0, pad=2**18):
    x = sig.samples((np.arange(int(sig.duration_s * fs) + 10) + 0.5) / fs)
    X = np.fft.rfft(x, n=pad) / fs
    return np.fft.rfftfreq(pad, 1 / fs), np.abs(X) ** 2


def test_doublet_band_from_the_hand_spectrum():
    tp = 3.0
    sig = Doublet(tp, amplitude=1.0)
    # |X(f)| = 2 sin^2(pi f T) / (pi f); peak at x = pi f T with tan x = 2 x
    xpk = brentq(lambda x: math.tan(x) - 2 * x, 1.0, 1.4)
    e = lambda f: (2 * math.sin(math.pi * f * tp) ** 2 / (math.pi * f)) ** 2  # noqa: E731
    fpk = xpk / (math.pi * tp)
    half = e(fpk) / 2
    lo = brentq(lambda f: e(f) - half, 1e-6, fpk)
    hi = brentq(lambda f: e(f) - half, fpk, 1 / tp)
    assert fpk == pytest.approx(0.371 / tp, rel=1e-3)
    assert sig.band_hz == pytest.approx((lo, hi), rel=1e-6)
    # and the sampled signal's FFT agrees with the hand spectrum
    f, ex = _fft_energy(sig)
    m = (f > 0.01) & (f < 1.0)
    assert_allclose(ex[m], [e(v) for v in f[m]], rtol=0.02, atol=1e-3 * e(fpk))


def test_3211_band_from_the_sampled_signal():
    tp = 0.5
    sig = Multistep3211(tp)
    f, ex = _fft_energy(sig)
    i = np.argmax(ex)
    above = ex >= ex[i] / 2
    lo_i = i
    while above[lo_i - 1]:
        lo_i -= 1
    hi_i = i
    while above[hi_i + 1]:
        hi_i += 1
    lo, hi = sig.band_hz
    df = f[1] - f[0]
    assert lo == pytest.approx(f[lo_i], abs=2 * df) and hi == pytest.approx(f[hi_i], abs=2 * df)
    # the 3-2-1-1 is the wider-band input: its half-power band spans more than the doublet's
    d = Doublet(tp).band_hz
    assert hi / lo > 2 * d[1] / d[0]


# --------------------------------------------------------------------------- common


ALL = [
    QuadraticSweep(0.5, 15.0, 60.0, amplitude=0.6, fade_in_s=3, fade_out_s=2),
    LinearSweep(1.0, 10.0, 20.0, fade_in_s=1, fade_out_s=1),
    LogSweep(0.2, 20.0, 30.0, fade_in_s=2, fade_out_s=2),
    Prbs(9, 0.05, 2, amplitude=0.04),
    Doublet(3.0, amplitude=0.5),
    Multistep3211(0.4, amplitude=0.1),
]


@pytest.mark.parametrize("sig", ALL, ids=lambda s: type(s).__name__)
def test_scalar_and_vectorised_paths_agree(sig):
    rng = np.random.default_rng(1)
    t = np.concatenate([rng.uniform(-1, sig.duration_s + 1, 3000), [0.0, sig.duration_s]])
    assert_allclose([sig(float(x)) for x in t], sig.samples(t), atol=1e-12)
    assert isinstance(sig(1.0), float)
    lo, hi = sig.band_hz
    assert 0 < lo < hi


@pytest.mark.parametrize("sig", ALL, ids=lambda s: type(s).__name__)
def test_make_signal_round_trips_params(sig):
    p = sig.params()
    rebuilt = make_signal(p.pop("type"), p)
    assert rebuilt == sig and type(rebuilt) is type(sig)


def test_make_signal_errors_name_the_parameter():
    for typ, params, field in [
        ("chirp", {}, "type"),
        ("quadratic_sweep", {"f_start_hz": 0.5, "f_end_hz": 15}, "duration_s"),
        ("quadratic_sweep", {"f_start_hz": "a", "f_end_hz": 15, "duration_s": 60}, "f_start_hz"),
        ("quadratic_sweep", {"f_start_hz": 1, "f_end_hz": 15, "duration_s": 60, "fade": 1}, "fade"),
        ("prbs", {"order": 7.5, "bit_s": 0.1}, "order"),
        ("prbs", {"order": 7, "bit_s": True}, "bit_s"),
        ("quadratic_sweep", {"f_start_hz": 1, "f_end_hz": 15, "duration_s": 60, "vertex_zero": 1}, "vertex_zero"),
    ]:
        with pytest.raises(SignalParameterError) as exc:
            make_signal(typ, params)
        assert exc.value.field == field, (typ, params)
    assert set(SIGNAL_TYPES) == {"quadratic_sweep", "linear_sweep", "log_sweep", "prbs", "doublet", "3211"}
