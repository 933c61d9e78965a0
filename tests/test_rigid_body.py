"""sim/rigid_body.py: the 13-state derivative against scipy's Rotation, and one RK4 step against
scipy's solve_ivp (an independent integrator run to tight tolerance)."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from antx_offboard.sim.rigid_body import derivative, rk4, rk4_step

G = 9.80665
R0 = Rotation.from_euler("ZYX", [0.7, -0.3, 0.2])          # yaw, pitch, roll
X0, Y0, Z0, W0 = R0.as_quat()                               # scipy: scalar last
STATE = [1.0, -2.0, -3.0, 0.4, -0.3, 0.2, 0.3, -0.2, 0.5, W0, X0, Y0, Z0]
ACC = (0.5, -0.25, -9.0, 1.5, -0.5, 0.25)                  # ax, ay, az, dp, dq, dr


def test_derivative_matches_scipy_rotation():
    d = derivative(STATE, *ACC, G)
    vel, rates = np.array(STATE[3:6]), np.array(STATE[6:9])
    np.testing.assert_allclose(d[0:3], R0.apply(vel), atol=1e-12)
    # body acceleration = specific force + gravity in body - omega x v
    want = np.array(ACC[:3]) + R0.inv().apply([0.0, 0.0, G]) - np.cross(rates, vel)
    np.testing.assert_allclose(d[3:6], want, atol=1e-12)
    np.testing.assert_allclose(d[6:9], ACC[3:], atol=0)
    # q' = 0.5 q (x) (0, omega): scipy composes R(t + h) = R(t) * exp(h omega), finite difference
    h = 1e-6
    x, y, z, w = (R0 * Rotation.from_rotvec(rates * h)).as_quat()
    np.testing.assert_allclose(d[9:13], (np.array([w, x, y, z]) - STATE[9:13]) / h, atol=1e-6)


def test_rk4_step_matches_solve_ivp():
    def f(_t, y):
        return derivative(list(y), *ACC, G)

    ref = solve_ivp(f, (0.0, 0.004), STATE, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    np.testing.assert_allclose(rk4(lambda y: derivative(y, *ACC, G), STATE, 0.004), ref, atol=1e-11)


def test_rk4_step_matches_solve_ivp_and_rk4_bit_for_bit():
    # the plants' written-out integrator: the same step as rk4 of derivative, to the last bit
    def acc(u, v, w, p, q, r):
        return (ACC[0] - 0.3 * u + 0.1 * q, ACC[1] - 0.3 * v, ACC[2] - 0.5 * w,
                ACC[3] - 2.0 * p, ACC[4] - 2.0 * q * r, ACC[5] - 0.7 * r)

    def f(_t, y):
        return derivative(list(y), *acc(*y[3:9]), G)

    ref = solve_ivp(f, (0.0, 0.004), STATE, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    got = rk4_step(STATE, acc, 0.004, G)
    np.testing.assert_allclose(got, ref, atol=1e-11)
    assert list(got) == rk4(lambda y: derivative(y, *acc(*y[3:9]), G), STATE, 0.004)
