"""Rigid-body kinematics and the fixed-step integrator the plants share. Pure, plain floats.

State vector (13 floats, a list)::

    y = [x, y, z, u, v, w, p, q, r, qw, qx, qy, qz]

position NED [m], velocity in the FRD body frame [m/s], body rates [rad/s], attitude as a
Hamilton unit quaternion body -> NED. ``derivative`` adds what every plant has in common to the
plant's own body-axis accelerations: gravity projected into the body, the Coriolis terms of
body-axis translational dynamics, ``R(q) [u v w]`` and the quaternion kinematics (geometry).
Plain floats, not numpy: at 13 states numpy's per-call overhead would dominate.
"""

from __future__ import annotations

from collections.abc import Callable

from ..geometry import gravity_body, quat_derivative, quat_rotate

__all__ = ["derivative", "rk4"]


def derivative(y: list[float], ax: float, ay: float, az: float,
               dp: float, dq: float, dr: float, g: float) -> list[float]:
    """``dy/dt`` of the rigid body.

    Parameters
    ----------
    y : list of float
        The 13-element state (module docstring).
    ax, ay, az : float
        Body-axis acceleration from everything but gravity [m/s^2] (aerodynamics, thrust).
    dp, dq, dr : float
        Angular acceleration [rad/s^2].
    g : float
        Gravity [m/s^2], along NED +z.
    """
    _, _, _, u, v, w, p, q, r, qw, qx, qy, qz = y
    quat = (qw, qx, qy, qz)
    gx, gy, gz = gravity_body(quat, g)
    dx, dyy, dz = quat_rotate(quat, (u, v, w))
    dqw, dqx, dqy, dqz = quat_derivative(quat, (p, q, r))
    return [dx, dyy, dz,
            ax + gx + r * v - q * w,
            ay + gy + p * w - r * u,
            az + gz + q * u - p * v,
            dp, dq, dr, dqw, dqx, dqy, dqz]


def rk4(f: Callable[..., list[float]], y0: list[float], dt: float, *args: object) -> list[float]:
    """One classic Runge-Kutta 4 step of ``y' = f(y, *args)`` over ``dt`` (``args`` held)."""
    h, d6 = 0.5 * dt, dt / 6.0
    k1 = f(y0, *args)
    k2 = f([a + h * b for a, b in zip(y0, k1)], *args)
    k3 = f([a + h * b for a, b in zip(y0, k2)], *args)
    k4 = f([a + dt * b for a, b in zip(y0, k3)], *args)
    return [a + d6 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(y0, k1, k2, k3, k4)]
