"""Identification core on synthetic data generated here through scipy.signal (independent of
the emulator): exact recovery without noise, Cramér-Rao sigmas vs the scatter over noise seeds,
one-line errors on bad input."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy import signal

from antx_offboard.files import load_model
from antx_offboard.ident import AxisData, IdentError, identify_axis, to_model, validate_axis
from antx_offboard.ident.stats import nrmse, vaf_pct
from antx_offboard.model import statespace as ss
from antx_offboard.paths import default_model_path

TS = 0.004
MODEL = load_model(default_model_path())
#: starting values 20 % off every parameter (Y_p = 0 stays 0)
START = MODEL.with_values({k: v * 1.2 for k, v in MODEL.values().items()})


def _sweep(T: float = 60.0, f0: float = 0.3, f1: float = 15.0) -> np.ndarray:
    t = np.arange(0.0, T, TS)
    ph = 2 * np.pi * (f0 * t + (f1 - f0) * t ** 3 / (3 * T ** 2))
    env = np.clip(t / 3, 0, 1) * np.clip((T - t) / 2, 0, 1)
    return np.concatenate([np.zeros(500), np.sin(ph) * env, np.zeros(1000)])


@functools.lru_cache(maxsize=None)
def _closed_loop_states(axis: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
    """The unstable 3-state axis (default model) held by a state feedback on the sampled
    states, sweep injected at its input (closed-loop injection, as flown); the plant
    discretized for the held input (scipy.signal.cont2discrete, zoh) and the closed loop run
    by scipy.signal.dlsim. Returns (t, u, x, state names); noise-free, cached."""
    sys_ = ss.longitudinal(MODEL) if axis == "longitudinal" else ss.lateral(MODEL)
    A, B = sys_.A, sys_.B
    K = signal.place_poles(A, B, [-3.0, -4.0, -5.0]).gain_matrix
    Phi, Gam, *_ = signal.cont2discrete((A, B, np.eye(3), np.zeros((3, 1))), TS, method="zoh")
    inj = 0.015 * _sweep()
    t = np.arange(len(inj)) * TS
    _, _, x = signal.dlsim((Phi - Gam @ K, Gam, np.eye(3), np.zeros((3, 1)), TS), inj, t)
    u = (-(K @ x.T)).ravel() + inj
    return t, u, x, sys_.states


def _closed_loop_sweep(axis: str, noise: float = 0.0, seed: int = 0) -> AxisData:
    """``_closed_loop_states`` measured with white noise of ``noise`` x the state's std."""
    t, u, x, states = _closed_loop_states(axis)
    rng = np.random.default_rng(seed)
    y = {n: x[:, i] + noise * np.std(x[:, i]) * rng.standard_normal(len(t))
         for i, n in enumerate(states)}
    return AxisData(axis, t, u, y, TS, band_hint_hz=(0.3, 15.0))


def _prbs_first_order(axis: str, a: float, b: float, out: str, amp: float = 0.04,
                      noise: float = 0.0, seed: int = 0, lag: float = 0.0) -> AxisData:
    """x' = a x + b act, held PRBS input. With ``lag``: the actuator as a digital first-order
    filter act += (u - act) (1 - exp(-Ts/lag)) updated each sample before the plant step (the
    bundled emulator's scheme), the plant stepped exactly (cont2discrete, zoh)."""
    seq = signal.max_len_seq(9)[0] * 2.0 - 1.0
    u = amp * np.repeat(np.tile(seq, 2), int(round(0.05 / TS)))
    t = np.arange(len(u)) * TS
    if not lag:
        _, y, _ = signal.lsim(signal.lti([b], [1.0, -a]), u, t, interp=False)
    else:
        phi, gam, *_ = signal.cont2discrete((np.array([[a]]), np.array([[b]]), np.eye(1),
                                             np.zeros((1, 1))),
                                            TS, method="zoh")
        k = 1.0 - np.exp(-TS / lag)
        act, x, y = 0.0, 0.0, np.zeros(len(u))
        for i in range(len(u)):
            y[i] = x
            act += (u[i] - act) * k
            x = float(phi[0, 0] * x + gam[0, 0] * act)
    y = y + noise * np.random.default_rng(seed).standard_normal(len(t))
    return AxisData(axis, t, u, {out: y}, TS)


# ----------------------------------------------------------------------------- metrics


def test_small_matrix_exponential_matches_scipy():
    from scipy.linalg import expm

    from antx_offboard.ident.freqdomain import _expm_small

    rng = np.random.default_rng(1)
    for scale in (1e-3, 0.3, 3.0, 40.0):
        M = scale * rng.standard_normal((4, 4))
        np.testing.assert_allclose(_expm_small(M), expm(M), rtol=1e-11, atol=1e-13 * np.exp(scale))


def test_vaf_and_nrmse_by_hand():
    y = np.array([1.0, -1.0, 1.0, -1.0])
    yhat = np.array([0.5, -0.5, 0.5, -0.5])
    # var(y - yhat) = 0.25, var(y) = 1 -> VAF 75 %; ||e|| = 1, ||y - mean|| = 2 -> 0.5
    assert vaf_pct(y, yhat) == pytest.approx(75.0)
    assert nrmse(y, yhat) == pytest.approx(0.5)


# ----------------------------------------------------------------------------- noise-free


@pytest.mark.parametrize("axis", ["longitudinal", "lateral"])
def test_frequency_domain_recovers_the_model_without_noise(axis):
    res = identify_axis(_closed_loop_sweep(axis), START, actuator_lag=False)
    assert res.method == "frequency"
    for k, e in res.parameters.items():
        truth = MODEL.value(k)
        if truth == 0.0:  # Y_p: zero in the truth, estimated near zero
            assert abs(e.value) < 1e-3
        else:
            assert e.value == pytest.approx(truth, rel=0.01), k
    assert abs(res.extra["delay_s"].value) < 1e-4
    assert all(f.vaf_pct > 99.9 for f in res.fit.values())
    assert res.band_hz[0] >= 0.3 and res.band_hz[1] <= 15.0


@pytest.mark.parametrize("axis,a_name,b_name,out", [
    ("directional", "N_r", "N_d", "r"), ("vertical", "Z_w", "Z_d", "w")])
def test_time_domain_recovers_the_model_and_actuator_lag_without_noise(axis, a_name, b_name, out):
    data = _prbs_first_order(axis, MODEL.value(a_name), MODEL.value(b_name), out, lag=0.03)
    res = identify_axis(data, START)
    assert res.method == "time"
    assert res.parameters[a_name].value == pytest.approx(MODEL.value(a_name), rel=0.01)
    assert res.parameters[b_name].value == pytest.approx(MODEL.value(b_name), rel=0.01)
    assert res.extra["tau_act_s"].value == pytest.approx(0.03, rel=0.01)
    assert res.fit[out].vaf_pct > 99.9


def test_rate_loop_first_order_plus_delay_recovered():
    tau, d = 0.05, 0.012
    seq = signal.max_len_seq(8)[0] * 2.0 - 1.0
    sp = 0.5 * np.repeat(np.tile(seq, 2), 25)
    t = np.arange(len(sp)) * TS
    # delay by an exact number of samples (3 x 4 ms), then the first-order lag (ZOH)
    n = 3
    spd = np.concatenate([np.full(n, sp[0]), sp[:-n]])
    _, q, _ = signal.lsim(signal.lti([1 / tau], [1, 1 / tau]), spd, t, interp=False)
    res = identify_axis(AxisData("pitch", t, sp, {"q": q}, TS), MODEL)
    assert res.parameters["tau_s"].value == pytest.approx(tau, rel=0.01)
    assert res.parameters["delay_s"].value == pytest.approx(d, rel=0.01)
    model = to_model(MODEL, [res, *(identify_axis(AxisData(ax, t, sp, {o: q}, TS), MODEL)
                                    for ax, o in (("roll", "p"), ("yaw", "r")))])
    assert model.rate_loop is not None
    assert model.rate_loop.pitch.tau_s.value == pytest.approx(tau, rel=0.01)


# ----------------------------------------------------------------------------- with noise


@pytest.mark.parametrize("axis", ["longitudinal", "lateral"])
def test_frequency_domain_sigmas_match_the_scatter_over_noise_seeds(axis):
    est, sig = [], []
    for seed in range(10):
        res = identify_axis(_closed_loop_sweep(axis, noise=0.05, seed=seed), MODEL,
                            actuator_lag=False)
        est.append([e.value for e in res.parameters.values()])
        sig.append([e.sigma for e in res.parameters.values()])
    ratio = np.mean(sig, axis=0) / np.std(est, axis=0, ddof=1)
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio


@pytest.mark.parametrize("axis,a_name,b_name,out", [
    ("directional", "N_r", "N_d", "r"), ("vertical", "Z_w", "Z_d", "w")])
def test_time_domain_sigmas_match_the_scatter_over_noise_seeds(axis, a_name, b_name, out):
    est, sig = [], []
    for seed in range(12):
        data = _prbs_first_order(axis, MODEL.value(a_name), MODEL.value(b_name), out,
                                 noise=0.02, seed=seed)
        res = identify_axis(data, MODEL, delay=False, actuator_lag=False)
        est.append([res.parameters[k].value for k in (a_name, b_name)])
        sig.append([res.parameters[k].sigma for k in (a_name, b_name)])
    ratio = np.mean(sig, axis=0) / np.std(est, axis=0, ddof=1)
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio


def test_poorly_determined_parameter_flagged_and_fixed_at_zero():
    # GIVEN lateral data whose truth has Y_p = 0, with noise
    data = _closed_loop_sweep("lateral", noise=0.2, seed=3)
    # WHEN identified with a 50 % threshold and fix-at-zero
    res = identify_axis(data, MODEL, actuator_lag=False, sigma_threshold_pct=50.0,
                        fix_flagged=True)
    # THEN Y_p was flagged, fixed at zero, the rest re-estimated
    assert res.refit
    assert res.parameters["Y_p"].fixed and res.parameters["Y_p"].value == 0.0
    assert res.parameters["L_d"].value == pytest.approx(MODEL.value("L_d"), rel=0.02)


def test_validation_on_a_second_data_set():
    res = identify_axis(_closed_loop_sweep("longitudinal", noise=0.05, seed=1), MODEL,
                        actuator_lag=False)
    val = validate_axis(res, _closed_loop_sweep("longitudinal", noise=0.05, seed=2), MODEL)
    assert set(val) == {"q", "u"} and all(v.vaf_pct > 99.0 for v in val.values())
    d = _prbs_first_order("directional", MODEL.value("N_r"), MODEL.value("N_d"), "r",
                          noise=0.02, seed=1)
    res = identify_axis(d, MODEL, delay=False, actuator_lag=False)
    d2 = _prbs_first_order("directional", MODEL.value("N_r"), MODEL.value("N_d"), "r",
                           noise=0.02, seed=2)
    val = validate_axis(res, d2, MODEL)
    assert val["r"].vaf_pct == pytest.approx(res.fit["r"].vaf_pct, abs=1.0)


# ----------------------------------------------------------------------------- bad input


def _one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert "\n" not in msg and msg
    return msg


def test_window_too_short_is_a_one_line_error():
    d = _closed_loop_sweep("longitudinal")
    short = AxisData("longitudinal", d.t[:300], d.u[:300], {k: v[:300] for k, v in d.y.items()},
                     TS)
    with pytest.raises(IdentError) as e:
        identify_axis(short, MODEL)
    assert "too short" in _one_line(e)


def test_no_excitation_is_a_one_line_error():
    t = np.arange(5000) * TS
    flat = AxisData("directional", t, np.zeros_like(t), {"r": np.zeros_like(t)}, TS)
    with pytest.raises(IdentError) as e:
        identify_axis(flat, MODEL)
    assert "no excitation" in _one_line(e)


def test_band_too_narrow_for_the_window_is_a_one_line_error():
    d = _closed_loop_sweep("longitudinal")
    with pytest.raises(IdentError) as e:
        identify_axis(d, MODEL, band_hz=(1.0, 1.05))
    assert "too short or band too narrow" in _one_line(e)
