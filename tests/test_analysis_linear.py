"""Nominal linear loop (analysis.linear): poles against a loop assembled by hand from the thesis
matrices (Tables 1-4) and Table 5 gains, margins against python-control."""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest

from antx_offboard.analysis.linear import analyze_nominal, loop_at, margins_of
from antx_offboard.analysis.preflight import preflight
from antx_offboard.files import load_config, load_model
from antx_offboard.paths import default_model_path

G = 9.80665
# thesis Tables 1-4 (Y_p excluded, as in the model file)
TH = {"X_u": -0.1015, "X_q": -0.043954, "X_d": 6.8626, "M_u": 3.191, "M_q": 0.72024, "M_d": 574.61,
          "Y_v": -0.27567, "Y_p": 0.0, "Y_d": -2.645, "L_v": 3.7846, "L_p": 1.1364, "L_d": 686.6,
          "N_r": -17.981, "N_d": 257.06, "Z_w": -0.615141, "Z_d": -23.748}
# Table 5 gains; filters and the yaw-angle gain of configs/default.yaml
KP_A, KI_A, KD_A = 136.0, 200.0, 20.0
KP_V, KI_V = 1.8, 1.0
KP_R, KI_R = 45.0, 625.0
# (zeta 0.8 / 0.9 instead of the config's 1.0: a critically damped filter is a double pole, which
# any discretisation splits by O(sqrt(dt)), too sensitive for a pole-by-pole comparison)
K_YAW, TAU_V, WN, ZETA, WN_Y, ZETA_Y = 2.5, 0.35, 12.0, 0.8, 4.0, 0.9
TAU_A = 0.03


class _Lin:
    """Tiny helper: rows of a continuous A matrix written as {state: coefficient}."""

    def __init__(self, names):
        self.ix = {n: i for i, n in enumerate(names)}
        self.A = np.zeros((len(names), len(names)))

    def vec(self, **terms):
        v = np.zeros(len(self.ix))
        for k, c in terms.items():
            v[self.ix[k]] += c
        return v

    def set(self, name, v):
        self.A[self.ix[name]] = v


def _horizontal(lateral: bool) -> np.ndarray:
    """Roll (+v) or pitch (+u) axis: NDI attitude PID under the velocity PI, torque stage."""
    if lateral:
        F, D, R, Kf, _Kv, _Kr, Kd, Kfd, sg = "Y_v", "L_v", "L_p", "Y_p", None, None, "L_d", "Y_d", 1.0
    else:
        F, D, R, Kf, _Kv, _Kr, Kd, Kfd, sg = "X_u", "M_u", "M_q", "X_q", None, None, "M_d", "X_d", -1.0
    L = _Lin(["vel", "rate", "ang", "act", "vf", "vr", "vrd", "iv", "af", "afd", "ia"])
    t = TH
    v = L.vec
    vfd = v(vf=-1 / TAU_V)
    e_v = v(vr=1, vel=-1)
    nu_v = vfd + KP_V * e_v + KI_V * v(iv=1)
    # inversion of the translational model: lateral phi_c = (nu_v - Y_v v - Y_p p)/g,
    # longitudinal theta_c = -(nu_u - X_u u - X_q q)/g
    ang_c = sg * (nu_v - t[F] * v(vel=1) - t[Kf] * v(rate=1)) / G
    afdd = WN**2 * (ang_c - v(af=1)) - 2 * ZETA * WN * v(afd=1)
    e = v(af=1, ang=-1)
    ed = v(afd=1, rate=-1)
    nu = afdd + KD_A * ed + KP_A * e + KI_A * v(ia=1)
    d = (nu - t[D] * v(vel=1) - t[R] * v(rate=1)) / t[Kd]
    L.set("act", (d - v(act=1)) / TAU_A)
    L.set("vel", t[F] * v(vel=1) + t[Kf] * v(rate=1) + sg * G * v(ang=1) + t[Kfd] * v(act=1))
    L.set("rate", t[D] * v(vel=1) + t[R] * v(rate=1) + t[Kd] * v(act=1))
    L.set("ang", v(rate=1))
    L.set("vf", vfd)
    L.set("vr", v(vrd=1))
    L.set("vrd", WN**2 * v(vf=1, vr=-1) - 2 * ZETA * WN * v(vrd=1))
    L.set("iv", e_v)
    L.set("af", v(afd=1))
    L.set("afd", afdd)
    L.set("ia", e)
    return L.A


def _directional() -> np.ndarray:
    L = _Lin(["r", "psi", "act", "pf", "pfd", "ir"])
    t, v = TH, L.vec
    pfdd = WN_Y**2 * v(pf=-1) - 2 * ZETA_Y * WN_Y * v(pfd=1)
    r_c = v(pfd=1) + K_YAW * v(pf=1, psi=-1)
    r_cd = pfdd + K_YAW * v(pfd=1, r=-1)
    nu = r_cd + KP_R * (r_c - v(r=1)) + KI_R * v(ir=1)
    d = (nu - t["N_r"] * v(r=1)) / t["N_d"]
    L.set("act", (d - v(act=1)) / TAU_A)
    L.set("r", t["N_r"] * v(r=1) + t["N_d"] * v(act=1))
    L.set("psi", v(r=1))
    L.set("pf", v(pfd=1))
    L.set("pfd", pfdd)
    L.set("ir", r_c - v(r=1))
    return L.A


def _vertical() -> np.ndarray:
    L = _Lin(["w", "act", "wf", "iw"])
    t, v = TH, L.vec
    nu = v(wf=-1 / TAU_V) + KP_V * v(wf=1, w=-1) + KI_V * v(iw=1)
    d = (nu - t["Z_w"] * v(w=1)) / t["Z_d"]
    L.set("act", (d - v(act=1)) / TAU_A)
    L.set("w", t["Z_w"] * v(w=1) + t["Z_d"] * v(act=1))
    L.set("wf", v(wf=-1 / TAU_V))
    L.set("iw", v(wf=1, w=-1))
    return L.A


@pytest.fixture(scope="module")
def setup():
    cfg = load_config()
    filters = dataclasses.replace(cfg.controller.filters, attitude_zeta=ZETA, yaw_zeta=ZETA_Y)
    cfg = dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, filters=filters))
    return cfg, load_model(default_model_path())


def test_nominal_poles_match_hand_assembled_thesis_loop(setup):
    # GIVEN the torque stage at 2000 Hz (the discrete loop close to the continuous one)
    cfg, model = setup
    nom, _ = analyze_nominal(model, cfg.controller, output="torque", rate_hz=2000.0, channels=())
    s = np.log(nom.poles[np.abs(nom.poles) > 1e-9].astype(complex)) * 2000.0
    slow = np.sort_complex(s[np.abs(s) < 150.0])
    # WHEN the same loop is written by hand in continuous time
    hand = np.concatenate([np.linalg.eigvals(a) for a in
                           (_horizontal(True), _horizontal(False), _directional(), _vertical())])
    hand = np.sort_complex(hand[np.abs(hand) < 150.0])
    # THEN the closed-loop poles agree (one sample of delay + ZOH at 2 kHz: < 2 %)
    assert nom.stable
    assert len(slow) == len(hand) == 32
    for p in hand:
        d = np.min(np.abs(slow - p))
        assert d <= 0.02 * abs(p) + 0.02, (p, d)


def test_poles_at_250hz_close_to_continuous_and_stable(setup):
    cfg, model = setup
    nom, _ = analyze_nominal(model, cfg.controller, output="torque", channels=())
    assert nom.stable and nom.spectral_radius < 1.0
    s = np.log(nom.poles[np.abs(nom.poles) > 1e-9].astype(complex)) * cfg.controller.rate_hz
    hand = np.concatenate([np.linalg.eigvals(a) for a in
                           (_horizontal(True), _horizontal(False), _directional(), _vertical())])
    # the slow (outer-loop, filter) poles barely move with the 4 ms sampling
    for p in hand[np.abs(hand) < 5.0]:
        assert np.min(np.abs(s - p)) <= 0.05 * abs(p) + 0.01


def test_disk_margin_matches_python_control(setup):
    cfg, model = setup
    _nom, cl = analyze_nominal(model, cfg.controller, output="torque", channels=())
    w = np.logspace(-2, np.log10(780.0), 800)
    L = loop_at(cl, "roll")
    mine = margins_of(L, "roll", w)
    L = L.to_control()
    dm, dgm_db, dpm = control.disk_margins(L, w, skew=0.0)
    assert mine.disk_margin == pytest.approx(float(dm), rel=1e-6)
    assert 20 * np.log10(mine.disk_gain_margin) == pytest.approx(float(dgm_db), rel=1e-6)
    assert mine.disk_phase_margin_deg == pytest.approx(float(dpm), rel=1e-6)
    gm, pm, _sm, _wpc, wgc, _wms = control.stability_margins(control.frd(L, w))
    assert mine.phase_margin_deg == pytest.approx(pm, rel=1e-3)
    assert mine.gain_margin == pytest.approx(gm, rel=1e-3)
    assert mine.delay_margin_s == pytest.approx(np.radians(pm) / wgc, rel=2e-3)


def test_loop_cut_at_roll_input_matches_hand_loop_gain(setup):
    # single-axis check of the cut: at 2 kHz the roll loop gain near crossover equals the
    # continuous hand loop's: break the actuator input of the hand roll axis
    cfg, model = setup
    _nom, cl = analyze_nominal(model, cfg.controller, output="torque", rate_hz=2000.0, channels=())
    A = _horizontal(True)
    act = 3
    Bw = np.zeros((11, 1)); Bw[act, 0] = 1 / TAU_A          # w enters where d entered
    Acut = A.copy(); Acut[act] = 0.0; Acut[act, act] = -1 / TAU_A
    Cz = (A[act] + np.eye(11)[act] / TAU_A) * TAU_A          # d = tau_a * (a' + a/tau_a)
    # hand loop: w -> actuator -> airframe -> controller -> d ; L = -d/w
    Lh = control.ss(Acut, Bw, -Cz[None, :], 0.0)
    Ld = loop_at(cl, "roll")
    for w in (5.0, 18.0, 40.0):
        h = complex(Lh(1j * w))  # the cut is at the command, before the actuator lag
        dd = complex(Ld.response(np.array([w]))[0])
        assert abs(dd - h) <= 0.03 * abs(h), (w, dd, h)


def test_preflight_ok_for_thesis_model_and_unstable_for_bad_gains(setup):
    cfg, model = setup
    r = preflight(model, cfg.controller, output="torque")
    assert r.ok and r.stable and r.channel == "yaw" and r.disk_margin > 0.3
    gains = dataclasses.replace(cfg.controller.gains,
                                roll=dataclasses.replace(cfg.controller.gains.roll, ki=5000.0))
    bad = dataclasses.replace(cfg.controller, gains=gains)
    r2 = preflight(model, bad, output="torque")
    assert not r2.ok and not r2.stable and r2.channel == "roll"
    assert "roll" in r2.message and "baseline" in r2.message
