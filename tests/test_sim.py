"""Plant: the nonlinear wrapper must reduce to the thesis's linear models near hover."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from antx_offboard.files import load_model
from antx_offboard.model import lateral, longitudinal, vertical
from antx_offboard.paths import default_model_path
from antx_offboard.sim import Plant, PlantParams

DT = 1.0 / 500.0


@pytest.fixture(scope="module")
def model():
    return load_model(default_model_path())


def _fast_actuators():
    # actuator lag negligible so the plant is the bare identified model
    return PlantParams(dt_s=DT, actuator_tau_s=1e-9)


def test_trimmed_hover_holds_exactly(model):
    pl = Plant(model, _fast_actuators())
    pl.set_hover(5.0)
    for _ in range(5000):
        pl.step_torque(0.0, 0.0, 0.0, model.hover_thrust)
    s = pl.vehicle_state()
    assert abs(s.z_m + 5.0) < 1e-9 and abs(s.vx_m_s) < 1e-12 and s.t_s == pytest.approx(10.0)


@pytest.mark.parametrize("axis", ["longitudinal", "lateral"])
def test_small_torque_pulse_matches_linear_model(model, axis):
    # GIVEN hover, WHEN a 0.05 s pulse of 0.002 normalized torque, THEN for 0.5 s the nonlinear
    # plant follows scipy's simulation of the thesis state space (u|v, q|p, theta|phi).
    ss = longitudinal(model) if axis == "longitudinal" else lateral(model)
    t = np.arange(0, 0.5 + DT / 2, DT)
    inp = np.where(t < 0.05, 0.002, 0.0)
    sys_d = signal.cont2discrete((ss.A, ss.B, ss.C, ss.D), DT, method="zoh")
    Ad, Bd = sys_d[0], sys_d[1]
    x = np.zeros(3)
    y_lin = []
    for k in range(len(t)):
        y_lin.append(x.copy())
        x = Ad @ x + Bd[:, 0] * inp[k]
    y_lin = np.array(y_lin)
    pl = Plant(model, _fast_actuators())
    pl.set_hover(10.0)
    got = [[0.0, 0.0, 0.0]]
    for k in range(len(t) - 1):
        if axis == "longitudinal":
            pl.step_torque(0.0, inp[k], 0.0, model.hover_thrust)
            s = pl.vehicle_state()
            got.append([s.body_velocity[0], s.q_rad_s, s.pitch_rad])
        else:
            pl.step_torque(inp[k], 0.0, 0.0, model.hover_thrust)
            s = pl.vehicle_state()
            got.append([s.body_velocity[1], s.p_rad_s, s.roll_rad])
    got = np.array(got)
    scale = np.max(np.abs(y_lin), axis=0)
    assert_allclose(got / scale, y_lin / scale, atol=0.02)


def test_vertical_thrust_step_matches_first_order_model(model):
    # w' = Z_w w + Z_d dT: step dT = -0.02 -> w(t) = -Z_d*0.02/Z_w * (1 - exp(Z_w t)) ... sign: down positive
    Zw, Zd = -0.615141, -23.748
    pl = Plant(model, _fast_actuators())
    pl.set_hover(20.0)
    for _ in range(int(1.0 / DT)):
        pl.step_torque(0.0, 0.0, 0.0, model.hover_thrust - 0.02)
    w_expected = (Zd * -0.02 / -Zw) * (1 - math.exp(Zw * 1.0))
    assert pl.vehicle_state().vz_m_s == pytest.approx(w_expected, rel=1e-3)
    assert vertical(model).A[0, 0] == Zw


def test_rate_loop_tracks_rate_setpoint(model):
    pl = Plant(model, PlantParams(dt_s=1 / 250))
    pl.set_hover(10.0)
    # PX4's default yaw-rate P 0.2 against N_r = -17.98: the P part alone settles at
    # 0.2*N_d/(0.2*N_d - N_r) of the setpoint; the integrator removes the rest.
    Nd, Nr = 257.06, -17.981
    for _ in range(25):  # 0.1 s
        pl.step_rates(0.0, 0.0, 0.3, model.hover_thrust)
    assert pl.state.r == pytest.approx(0.3 * 0.2 * Nd / (0.2 * Nd - Nr), rel=0.12)
    for _ in range(3750):  # 15 s more: integrator time constant (0.2 N_d - N_r)/(0.1 N_d) = 2.7 s
        pl.step_rates(0.0, 0.0, 0.3, model.hover_thrust)
    assert pl.state.r == pytest.approx(0.3, abs=0.005)


def test_ground_contact_rest_and_liftoff(model):
    pl = Plant(model)
    for _ in range(250):
        pl.step_rates(0.0, 0.0, 0.0, 0.2)
    assert pl.state.landed and pl.state.z == 0.0
    for _ in range(250):
        pl.step_rates(0.0, 0.0, 0.0, 0.6)
    assert not pl.state.landed and pl.state.z < -0.1
    for _ in range(2500):
        pl.step_rates(0.0, 0.0, 0.0, 0.3)
    assert pl.state.landed and pl.state.z == 0.0


def test_steady_wind_drags_toward_wind_velocity(model):
    # u' = X_u (u - wind): attitude held level (torques zero would drift; use tiny dt check of sign)
    pl = Plant(model, _fast_actuators())
    pl.set_hover(10.0)
    pl.step_torque(0.0, 0.0, 0.0, model.hover_thrust, wind_ned=(2.0, 0.0, 0.0))
    # after one step u' = X_u*(0-2) > 0 -> u moves with the wind
    assert pl.state.u == pytest.approx(-0.1015 * -2.0 * DT, rel=0.05)


def test_measure_noise_draws_as_random_gauss():
    # sim.plant._normals draws what successive random.gauss calls draw (the stdlib is the
    # reference), leaving the generator in the same state, a cached second variate included
    import random as _random

    from antx_offboard.sim.plant import _normals

    for skip in (0, 1, 2):
        for n in (1, 2, 11, 12):
            a, b = _random.Random(5), _random.Random(5)
            for _ in range(skip):
                a.gauss()
                b.gauss()
            want = [a.gauss() for _ in range(n)] + [a.gauss()]
            got = _normals(b, n) + _normals(b, 1)
            assert got == want
            assert a.getstate() == b.getstate()
