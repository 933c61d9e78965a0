"""Rigid-body kinematics and the fixed-step integrator the plants share. Pure, plain floats.

State vector (13 floats, a list)::

    y = [x, y, z, u, v, w, p, q, r, qw, qx, qy, qz]

position NED [m], velocity in the FRD body frame [m/s], body rates [rad/s], attitude as a
Hamilton unit quaternion body -> NED. ``derivative`` adds what every plant has in common to the
plant's own body-axis accelerations: gravity projected into the body, the Coriolis terms of
body-axis translational dynamics, ``R(q) [u v w]`` and the quaternion kinematics (geometry).
Plain floats, not numpy: at 13 states numpy's per-call overhead would dominate.

``rk4_step`` is what the plants integrate with: the same classic RK4 of ``derivative`` as
``rk4``, written out on local floats (no lists, no per-stage ``derivative``, geometry or helper
calls: the four stages' kinematics inline; the positions, which no derivative reads, only in the
final sum). Every expression keeps ``derivative``'s (``geometry.gravity_body``, ``quat_rotate``,
``quat_derivative``) and ``rk4``'s order of operations, so the two give the same bits
(tests/test_rigid_body.py).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from ..geometry import gravity_body, quat_derivative, quat_rotate

__all__ = ["Accel", "derivative", "rk4", "rk4_step"]

#: ``acc(u, v, w, p, q, r) -> (ax, ay, az, dp, dq, dr)``: a plant's body-axis accelerations
#: from everything but gravity and Coriolis (the ``ax .. dr`` of ``derivative``), inputs held.
Accel = Callable[[float, float, float, float, float, float], tuple[float, float, float, float, float, float]]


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


def rk4_step(y: Sequence[float], acc: Accel, dt: float, g: float) -> tuple[float, ...]:
    """One classic RK4 step of the rigid body over ``dt``: ``rk4(f, y, dt)`` with
    ``f(y) = derivative(y, *acc(u, v, w, p, q, r), g)``, bit for bit.

    Parameters
    ----------
    y : sequence of float
        The 13-element state (module docstring).
    acc : callable
        The plant's body accelerations (``Accel``), called once per stage.
    dt : float
        Step [s].
    g : float
        Gravity [m/s^2], along NED +z.

    Returns
    -------
    tuple of float
        The 13-element state after the step (quaternion not renormalised).
    """
    x0, y0, z0, u0, v0, w0, p0, q0, r0, a0, b0, c0, d0 = y
    h, d6 = 0.5 * dt, dt / 6.0
    g2 = g * 2.0              # derivative's ``g * 2.0 * (...)`` evaluates g * 2.0 first
    # the stages written out: derivative's expressions on the stage's values, no calls; the
    # int constants of derivative and rk4 as floats (the same numbers, the float-float fast path)
    ax, ay, az, p1, q1, r1 = acc(u0, v0, w0, p0, q0, r0)
    x2, y2, z2 = b0 + b0, c0 + c0, d0 + d0
    xx, yy, zz = b0 * x2, c0 * y2, d0 * z2
    xy, xz, yz = b0 * y2, b0 * z2, c0 * z2
    wx, wy, wz = a0 * x2, a0 * y2, a0 * z2
    X1 = (1.0 - (yy + zz)) * u0 + (xy - wz) * v0 + (xz + wy) * w0
    Y1 = (xy + wz) * u0 + (1.0 - (xx + zz)) * v0 + (yz - wx) * w0
    Z1 = (xz - wy) * u0 + (yz + wx) * v0 + (1.0 - (xx + yy)) * w0
    u1 = ax + g2 * (b0 * d0 - a0 * c0) + r0 * v0 - q0 * w0
    v1 = ay + g2 * (c0 * d0 + a0 * b0) + p0 * w0 - r0 * u0
    w1 = az + g * (a0 * a0 - b0 * b0 - c0 * c0 + d0 * d0) + q0 * u0 - p0 * v0
    a1 = 0.5 * (-b0 * p0 - c0 * q0 - d0 * r0)
    b1 = 0.5 * (a0 * p0 + c0 * r0 - d0 * q0)
    c1 = 0.5 * (a0 * q0 + d0 * p0 - b0 * r0)
    d1 = 0.5 * (a0 * r0 + b0 * q0 - c0 * p0)
    us, vs, ws, ps, qs, rs = u0 + h * u1, v0 + h * v1, w0 + h * w1, p0 + h * p1, q0 + h * q1, r0 + h * r1
    ax, ay, az, p2, q2, r2 = acc(us, vs, ws, ps, qs, rs)
    qa, qb, qc, qd = a0 + h * a1, b0 + h * b1, c0 + h * c1, d0 + h * d1
    x2, y2, z2 = qb + qb, qc + qc, qd + qd
    xx, yy, zz = qb * x2, qc * y2, qd * z2
    xy, xz, yz = qb * y2, qb * z2, qc * z2
    wx, wy, wz = qa * x2, qa * y2, qa * z2
    X2 = (1.0 - (yy + zz)) * us + (xy - wz) * vs + (xz + wy) * ws
    Y2 = (xy + wz) * us + (1.0 - (xx + zz)) * vs + (yz - wx) * ws
    Z2 = (xz - wy) * us + (yz + wx) * vs + (1.0 - (xx + yy)) * ws
    u2 = ax + g2 * (qb * qd - qa * qc) + rs * vs - qs * ws
    v2 = ay + g2 * (qc * qd + qa * qb) + ps * ws - rs * us
    w2 = az + g * (qa * qa - qb * qb - qc * qc + qd * qd) + qs * us - ps * vs
    a2 = 0.5 * (-qb * ps - qc * qs - qd * rs)
    b2 = 0.5 * (qa * ps + qc * rs - qd * qs)
    c2 = 0.5 * (qa * qs + qd * ps - qb * rs)
    d2 = 0.5 * (qa * rs + qb * qs - qc * ps)
    us, vs, ws, ps, qs, rs = u0 + h * u2, v0 + h * v2, w0 + h * w2, p0 + h * p2, q0 + h * q2, r0 + h * r2
    ax, ay, az, p3, q3, r3 = acc(us, vs, ws, ps, qs, rs)
    qa, qb, qc, qd = a0 + h * a2, b0 + h * b2, c0 + h * c2, d0 + h * d2
    x2, y2, z2 = qb + qb, qc + qc, qd + qd
    xx, yy, zz = qb * x2, qc * y2, qd * z2
    xy, xz, yz = qb * y2, qb * z2, qc * z2
    wx, wy, wz = qa * x2, qa * y2, qa * z2
    X3 = (1.0 - (yy + zz)) * us + (xy - wz) * vs + (xz + wy) * ws
    Y3 = (xy + wz) * us + (1.0 - (xx + zz)) * vs + (yz - wx) * ws
    Z3 = (xz - wy) * us + (yz + wx) * vs + (1.0 - (xx + yy)) * ws
    u3 = ax + g2 * (qb * qd - qa * qc) + rs * vs - qs * ws
    v3 = ay + g2 * (qc * qd + qa * qb) + ps * ws - rs * us
    w3 = az + g * (qa * qa - qb * qb - qc * qc + qd * qd) + qs * us - ps * vs
    a3 = 0.5 * (-qb * ps - qc * qs - qd * rs)
    b3 = 0.5 * (qa * ps + qc * rs - qd * qs)
    c3 = 0.5 * (qa * qs + qd * ps - qb * rs)
    d3 = 0.5 * (qa * rs + qb * qs - qc * ps)
    us, vs, ws = u0 + dt * u3, v0 + dt * v3, w0 + dt * w3
    ps, qs, rs = p0 + dt * p3, q0 + dt * q3, r0 + dt * r3
    ax, ay, az, p4, q4, r4 = acc(us, vs, ws, ps, qs, rs)
    qa, qb, qc, qd = a0 + dt * a3, b0 + dt * b3, c0 + dt * c3, d0 + dt * d3
    x2, y2, z2 = qb + qb, qc + qc, qd + qd
    xx, yy, zz = qb * x2, qc * y2, qd * z2
    xy, xz, yz = qb * y2, qb * z2, qc * z2
    wx, wy, wz = qa * x2, qa * y2, qa * z2
    X4 = (1.0 - (yy + zz)) * us + (xy - wz) * vs + (xz + wy) * ws
    Y4 = (xy + wz) * us + (1.0 - (xx + zz)) * vs + (yz - wx) * ws
    Z4 = (xz - wy) * us + (yz + wx) * vs + (1.0 - (xx + yy)) * ws
    u4 = ax + g2 * (qb * qd - qa * qc) + rs * vs - qs * ws
    v4 = ay + g2 * (qc * qd + qa * qb) + ps * ws - rs * us
    w4 = az + g * (qa * qa - qb * qb - qc * qc + qd * qd) + qs * us - ps * vs
    a4 = 0.5 * (-qb * ps - qc * qs - qd * rs)
    b4 = 0.5 * (qa * ps + qc * rs - qd * qs)
    c4 = 0.5 * (qa * qs + qd * ps - qb * rs)
    d4 = 0.5 * (qa * rs + qb * qs - qc * ps)

    return (x0 + d6 * (X1 + 2.0 * X2 + 2.0 * X3 + X4), y0 + d6 * (Y1 + 2.0 * Y2 + 2.0 * Y3 + Y4),
            z0 + d6 * (Z1 + 2.0 * Z2 + 2.0 * Z3 + Z4), u0 + d6 * (u1 + 2.0 * u2 + 2.0 * u3 + u4),
            v0 + d6 * (v1 + 2.0 * v2 + 2.0 * v3 + v4), w0 + d6 * (w1 + 2.0 * w2 + 2.0 * w3 + w4),
            p0 + d6 * (p1 + 2.0 * p2 + 2.0 * p3 + p4), q0 + d6 * (q1 + 2.0 * q2 + 2.0 * q3 + q4),
            r0 + d6 * (r1 + 2.0 * r2 + 2.0 * r3 + r4), a0 + d6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
            b0 + d6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4), c0 + d6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4),
            d0 + d6 * (d1 + 2.0 * d2 + 2.0 * d3 + d4))
