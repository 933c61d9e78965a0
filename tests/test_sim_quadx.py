"""The sih_quadx plant (sim/quadx.py) and PX4's allocation (model/allocation.py), in process.

Expected numbers by hand from PX4 SIH's equations (sih.cpp), PX4's allocation normalization
(ControlAllocationPseudoInverse.cpp) and the SIH_* defaults; the model file's derivatives are
checked against finite differences of the plant, its rate_loop against a rate step.
"""

import math

import numpy as np
import pytest

from antx_offboard.files import load_model
from antx_offboard.model.allocation import QUADX_10040, allocation_matrix, effectiveness_matrix, mix
from antx_offboard.paths import config_dir, default_model_path
from antx_offboard.sim import Plant, QuadXParams, QuadXPlant

G = 9.80665
DT = 0.004
R2 = 1.0 / math.sqrt(2.0)
SIH_YAML = config_dir() / "models" / "sih_quadx.yaml"


# --------------------------------------------------------------------------- allocation

def test_effectiveness_of_airframe_10040_by_hand():
    # rotor i at (px, py), axis (0, 0, -1), CT 6.5: moment CT (-py, px, KM), thrust z -CT
    ct = 6.5
    want = np.array([
        [-ct, ct, ct, -ct],                 # roll:  -py
        [ct, -ct, ct, -ct],                 # pitch: +px
        [0.325, 0.325, -0.325, -0.325],     # yaw:   CT * KM (0.05, 0.05, -0.05, -0.05)
        [0, 0, 0, 0], [0, 0, 0, 0],
        [-ct, -ct, -ct, -ct],
    ])
    np.testing.assert_allclose(effectiveness_matrix(QUADX_10040), want)


def test_allocation_is_pxs_normalized_pseudo_inverse_by_hand():
    # pinv of orthogonal rows: B^T / |row|^2 -> roll entries 1/26; scale sqrt(4/26^2 / 2) = sqrt2/26
    # -> +-1/sqrt2; yaw entries 1/1.3 scaled by their max -> +-1; thrust mean |.| -> 1
    want = np.array([[-R2, R2, 1, 1], [R2, -R2, 1, 1], [R2, R2, -1, 1], [-R2, -R2, -1, 1]])
    np.testing.assert_allclose(allocation_matrix(), want, atol=1e-12)


def test_mix_clips_to_unit_interval():
    m = tuple(tuple(r) for r in allocation_matrix())
    assert mix(m, 0.0, 0.0, 0.0, 0.5) == pytest.approx((0.5,) * 4)
    assert mix(m, 0.0, 0.0, 1.0, 0.5) == pytest.approx((1.0, 1.0, 0.0, 0.0))
    assert mix(m, 1.0, 0.0, 0.0, 0.1) == pytest.approx((0.0, 0.1 + R2, 0.1 + R2, 0.0))


# --------------------------------------------------------------------------- hover, drag, lag

def test_hover_thrust_is_weight_over_four_rotors():
    assert QuadXPlant().hover_thrust == pytest.approx(1.0 * G / (4 * 5.0))      # 0.4903
    assert load_model(SIH_YAML).hover_thrust == pytest.approx(G / 20.0)


def test_holds_altitude_at_hover_thrust_and_climbs_at_drag_speed_at_half():
    p = QuadXPlant()
    p.set_hover(10.0)
    for _ in range(1250):
        p.step_torque(0.0, 0.0, 0.0, p.hover_thrust)
    assert p.state.z == pytest.approx(-10.0, abs=1e-9) and p.state.w == pytest.approx(0.0, abs=1e-9)
    # at PX4's MPC_THR_HOVER 0.5: excess 20 * 0.5 - m g = 0.193 N against KDV 1 N/(m/s), tau m/KDV = 1 s
    p.set_hover(10.0)
    for _ in range(2500):                   # 10 s >> 1 s
        p.step_torque(0.0, 0.0, 0.0, 0.5)
    assert p.ned_velocity()[2] == pytest.approx(-(10.0 - G) / 1.0, rel=1e-3)


def test_linear_drag_decays_velocity_with_m_over_kdv():
    p = QuadXPlant()
    p.set_hover(10.0)
    p.state.u = 1.0
    for _ in range(250):
        p.step_torque(0.0, 0.0, 0.0, p.hover_thrust)
    assert p.state.u == pytest.approx(math.exp(-1.0), rel=1e-6)


def test_motor_lag_is_sihs_first_order():
    p = QuadXPlant()
    p.set_hover(10.0)
    p.state.motors = [0.0] * 4
    for _ in range(10):
        p.step_torque(0.0, 0.0, 0.0, 0.8)
    # u += dt/tau (u_sp - u): u_n = 0.8 (1 - (1 - 0.08)^n); commanded values before the lag
    assert p.state.motors[0] == pytest.approx(0.8 * (1 - 0.92 ** 10))
    assert p.motor_outputs() == pytest.approx((0.8,) * 4)


def test_gyroscopic_coupling():
    # I q' = -(Ixx - Izz) r p: q' = 0.005 * p r / 0.025 = 0.2 p r
    p = QuadXPlant()
    p.set_hover(10.0)
    p.state.p, p.state.r = 1.0, 2.0
    p.step_torque(0.0, 0.0, 0.0, p.hover_thrust)
    assert p.state.q / DT == pytest.approx(0.2 * 1.0 * 2.0, rel=0.02)


def test_mismatch_perturbs_mass_inertia_tmax_ttau_by_five_percent_sigmas():
    base = QuadXParams()
    got = base.perturbed(np.random.default_rng(7), 2.0)
    z = np.random.default_rng(7).standard_normal(6)
    f = 1.0 + 2.0 * 0.05 * z
    assert (got.mass_kg, got.ixx, got.iyy, got.izz, got.t_max_n, got.t_tau_s) == pytest.approx(
        (1.0 * f[0], 0.025 * f[1], 0.025 * f[2], 0.030 * f[3], 5.0 * f[4], 0.05 * f[5]))
    assert (got.q_max_nm, got.l_roll_m, got.kdv, got.kdw) == (0.1, 0.2, 1.0, 0.025)


# --------------------------------------------------------------------------- model file

def _one_step_accel(roll=0.0, pitch=0.0, yaw=0.0, dthrust=0.0):
    """Body accelerations over one step from trimmed hover with motors already at the command."""
    p = QuadXPlant()
    p.set_hover(10.0)
    h = p.hover_thrust
    cmd = mix(p._mix, roll, pitch, yaw, h + dthrust)
    p.state.motors = list(cmd)
    p.step_torque(roll, pitch, yaw, h + dthrust)
    s = p.state
    return s.p / DT, s.q / DT, s.r / DT, s.w / DT


def test_model_derivatives_match_finite_differences_of_the_plant():
    m = load_model(SIH_YAML)
    d = 0.01
    assert _one_step_accel(pitch=d)[1] / d == pytest.approx(m.value("M_d"), rel=5e-3)
    assert _one_step_accel(roll=d)[0] / d == pytest.approx(m.value("L_d"), rel=5e-3)
    assert _one_step_accel(yaw=d)[2] / d == pytest.approx(m.value("N_d"), rel=5e-3)
    assert _one_step_accel(dthrust=d)[3] / d == pytest.approx(m.value("Z_d"), rel=5e-3)
    # hand: 4 (1/sqrt2) 0.2 m 5 N / 0.025 kg m^2, 4 * 0.1 N m / 0.03, -4 * 5 N / 1 kg
    assert m.value("M_d") == pytest.approx(4 * R2 * 0.2 * 5.0 / 0.025, rel=1e-5)
    assert m.value("N_d") == pytest.approx(0.4 / 0.03, rel=1e-5)
    assert (m.value("Z_w"), m.value("X_u"), m.value("L_p"), m.value("N_r")) == pytest.approx(
        (-1.0, -1.0, -0.025 / 0.025, -0.025 / 0.03), rel=1e-4)


def _rate_step(plant, axis, amp, dur):
    plant.set_hover(20.0)
    i = ("roll", "pitch", "yaw").index(axis)
    sp = [0.0, 0.0, 0.0]
    sp[i] = amp
    t, y = [], []
    for _ in range(round(dur / DT)):
        plant.step_rates(sp[0], sp[1], sp[2], plant.hover_thrust)
        t.append(plant.state.t_s)
        y.append((plant.state.p, plant.state.q, plant.state.r)[i])
    return np.array(t), np.array(y)


# antx yaw: a unity-gain first order describes it poorly (P-only DC gain 0.74 under N_r = -18,
# closed by the integrator over seconds), as its yaml comment says: rms bound only
@pytest.mark.parametrize("vehicle, axis, window, tol, first_order", [
    ("sih_quadx", "roll", 0.6, 0.07, True), ("sih_quadx", "pitch", 0.6, 0.07, True),
    ("sih_quadx", "yaw", 1.5, 0.05, True),
    ("antx", "roll", 0.6, 0.07, True), ("antx", "pitch", 0.6, 0.07, True), ("antx", "yaw", 1.5, 0.2, False),
])
def test_rate_step_matches_the_model_files_rate_loop(vehicle, axis, window, tol, first_order):
    if vehicle == "sih_quadx":
        model, plant = load_model(SIH_YAML), QuadXPlant()
    else:
        model = load_model(default_model_path())
        plant = Plant(model)
    rl = model.rate_loop.axis(axis)
    tau, delay = rl.tau_s.value, rl.delay_s.value
    amp = 0.3
    t, y = _rate_step(plant, axis, amp, window)
    want = np.where(t > delay, amp * (1 - np.exp(-(t - delay) / tau)), 0.0)
    rms = float(np.sqrt(np.mean((y - want) ** 2))) / amp
    assert rms < tol
    if not first_order:
        return
    # and the 63 % point lies near delay + tau
    t63 = t[np.argmax(y >= 0.632 * amp)]
    assert t63 == pytest.approx(delay + tau, abs=max(0.25 * (delay + tau), 3 * DT))
