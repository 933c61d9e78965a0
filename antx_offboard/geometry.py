"""Rotation maths, once: quaternions, ZYX Euler angles, DCMs, NED <-> body, angle wrapping.

Conventions (DESIGN.md): NED world frame, FRD body frame, ZYX Euler angles (roll phi, pitch
theta, yaw psi), Hamilton unit quaternions ``(w, x, y, z)`` rotating body -> NED, as PX4's
``matrix::Quatf``. ``R`` is the body-to-NED DCM: ``v_ned = R v_body``.

Pure and scalar on purpose: the control loop and the simulator call these per tick on plain
floats, where numpy's per-call overhead (or ``scipy.spatial.transform.Rotation``'s) costs more
than the arithmetic. ``tests/test_geometry.py`` checks every function against scipy's Rotation.
"""

from __future__ import annotations

import math

__all__ = [
    "Quat",
    "Vec3",
    "body_to_ned",
    "cross",
    "dcm_to_quat",
    "dot",
    "euler_to_dcm",
    "euler_to_quat",
    "gravity_body",
    "ned_to_body",
    "norm",
    "qcanon",
    "qconj",
    "qmul",
    "quat_between",
    "quat_body_z",
    "quat_derivative",
    "quat_rotate",
    "quat_rotate_inv",
    "quat_to_dcm",
    "quat_to_euler",
    "unit",
    "wrap_pi",
]

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]


# --------------------------------------------------------------------------- angles and vectors

def wrap_pi(a: float) -> float:
    """Wrap an angle to [-pi, pi) [rad]."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def norm(a: Vec3) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def unit(a: Vec3, fallback: Vec3 = (0.0, 0.0, 1.0)) -> Vec3:
    """``a / |a|``; ``fallback`` for a (near) zero vector."""
    n = norm(a)
    return (a[0] / n, a[1] / n, a[2] / n) if n > 1e-12 else fallback


# --------------------------------------------------------------------------- Euler angles

def euler_to_quat(roll: float, pitch: float, yaw: float) -> Quat:
    """ZYX (roll, pitch, yaw) [rad] -> unit quaternion (w, x, y, z), body -> NED."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def quat_to_euler(w: float, x: float, y: float, z: float) -> Vec3:
    """Unit quaternion (body -> NED) -> ZYX (roll, pitch, yaw) [rad]; pitch clamped at +-90 deg."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def euler_to_dcm(roll: float, pitch: float, yaw: float) -> tuple[Vec3, Vec3, Vec3]:
    """Body-to-NED rotation matrix R (``v_ned = R v_body``), rows as tuples."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        (cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy),
        (cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy),
        (-sp, sr * cp, cr * cp),
    )


def ned_to_body(roll: float, pitch: float, yaw: float, n: float, e: float, d: float) -> Vec3:
    """``R^T (n, e, d)``: a NED vector in the body frame of attitude (roll, pitch, yaw)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = euler_to_dcm(roll, pitch, yaw)
    return (r00 * n + r10 * e + r20 * d, r01 * n + r11 * e + r21 * d, r02 * n + r12 * e + r22 * d)


def body_to_ned(roll: float, pitch: float, yaw: float, u: float, v: float, w: float) -> Vec3:
    """``R (u, v, w)``: a body vector in NED."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = euler_to_dcm(roll, pitch, yaw)
    return (r00 * u + r01 * v + r02 * w, r10 * u + r11 * v + r12 * w, r20 * u + r21 * v + r22 * w)


# --------------------------------------------------------------------------- quaternions

def qmul(a: Quat, b: Quat) -> Quat:
    """Hamilton product ``a (x) b``."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def qconj(q: Quat) -> Quat:
    """Conjugate: the inverse of a unit quaternion."""
    return (q[0], -q[1], -q[2], -q[3])


def qcanon(q: Quat) -> Quat:
    """The same rotation with ``w >= 0``."""
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def quat_to_dcm(q: Quat) -> tuple[Vec3, Vec3, Vec3]:
    """Body-to-NED DCM of a unit quaternion."""
    w, x, y, z = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return (
        (1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)),
        (2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)),
        (2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)),
    )


def dcm_to_quat(R: tuple[Vec3, Vec3, Vec3]) -> Quat:
    """Body-to-NED DCM (rows as tuples) -> unit quaternion with ``w >= 0``.

    Shepperd's method: the largest of trace, R00, R11, R22 picks the well-conditioned branch.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = math.sqrt(1.0 + r00 - r11 - r22) * 2.0
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = math.sqrt(1.0 + r11 - r00 - r22) * 2.0
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = math.sqrt(1.0 + r22 - r00 - r11) * 2.0
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    return qcanon(q)


def quat_rotate(q: Quat, v: Vec3) -> Vec3:
    """``R(q) v``: body -> NED."""
    # the products carry the factor 2 of quat_to_dcm (exact in binary floating point: the same
    # numbers as 2 * (x * y - w * z) etc., in fewer operations; this runs 4x per sim step)
    w, x, y, z = q
    a, b, c = v
    x2, y2, z2 = x + x, y + y, z + z
    xx, yy, zz = x * x2, y * y2, z * z2
    xy, xz, yz = x * y2, x * z2, y * z2
    wx, wy, wz = w * x2, w * y2, w * z2
    return ((1 - (yy + zz)) * a + (xy - wz) * b + (xz + wy) * c,
            (xy + wz) * a + (1 - (xx + zz)) * b + (yz - wx) * c,
            (xz - wy) * a + (yz + wx) * b + (1 - (xx + yy)) * c)


def quat_rotate_inv(q: Quat, v: Vec3) -> Vec3:
    """``R(q)^T v``: NED -> body."""
    return quat_rotate(qconj(q), v)


def quat_body_z(q: Quat) -> Vec3:
    """Third column of R(q): the body z (down) axis expressed in NED."""
    w, x, y, z = q
    return (2 * (w * y + x * z), 2 * (y * z - w * x), w * w - x * x - y * y + z * z)


def gravity_body(q: Quat, g: float) -> Vec3:
    """``R(q)^T (0, 0, g)``: gravity [m/s^2] in the body frame."""
    w, x, y, z = q
    return (g * 2.0 * (x * z - w * y), g * 2.0 * (y * z + w * x), g * (w * w - x * x - y * y + z * z))


def quat_derivative(q: Quat, rates: Vec3) -> Quat:
    """Kinematics ``q' = 0.5 q (x) (0, p, q, r)`` for body rates (p, q, r) [rad/s]."""
    w, x, y, z = q
    p, qr, r = rates
    return (0.5 * (-x * p - y * qr - z * r),
            0.5 * (w * p + y * r - z * qr),
            0.5 * (w * qr + z * p - x * r),
            0.5 * (w * r + x * qr - y * p))


def quat_between(src: Vec3, dst: Vec3) -> Quat:
    """Shortest rotation taking ``src`` to ``dst`` (PX4 ``matrix::Quatf(src, dst)``)."""
    cr = cross(src, dst)
    d = dot(src, dst)
    if d < -1.0 + 1e-5:
        # 180 degrees: any axis orthogonal to src
        ax = cross(src, (1.0, 0.0, 0.0)) if abs(src[0]) < 0.9 else cross(src, (0.0, 1.0, 0.0))
        ax = unit(ax)
        return (0.0, ax[0], ax[1], ax[2])
    w = d + math.sqrt(dot(src, src) * dot(dst, dst))
    n = math.sqrt(w * w + dot(cr, cr))
    return (w / n, cr[0] / n, cr[1] / n, cr[2] / n)
