"""Typed vehicle state shared by the core (controller, safety, experiments) and the shell.

SI units, NED world frame, FRD body frame, ZYX Euler angles (roll phi, pitch theta, yaw psi).
Pure data: the link decodes MAVLink into this; the sim produces it directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["VehicleState", "euler_to_dcm", "euler_to_quat", "ned_to_body", "body_to_ned", "quat_to_euler", "wrap_pi"]


def wrap_pi(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def quat_to_euler(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Hamilton unit quaternion (body->NED) -> ZYX (roll, pitch, yaw) [rad]."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX (roll, pitch, yaw) [rad] -> Hamilton unit quaternion (w, x, y, z), body->NED."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def euler_to_dcm(roll: float, pitch: float, yaw: float) -> tuple[tuple[float, float, float], ...]:
    """Body-to-NED rotation matrix R (v_ned = R v_body), ZYX convention."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        (cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy),
        (cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy),
        (-sp, sr * cp, cr * cp),
    )


def ned_to_body(roll: float, pitch: float, yaw: float, n: float, e: float, d: float) -> tuple[float, float, float]:
    R = euler_to_dcm(roll, pitch, yaw)
    return (
        R[0][0] * n + R[1][0] * e + R[2][0] * d,
        R[0][1] * n + R[1][1] * e + R[2][1] * d,
        R[0][2] * n + R[1][2] * e + R[2][2] * d,
    )


def body_to_ned(roll: float, pitch: float, yaw: float, u: float, v: float, w: float) -> tuple[float, float, float]:
    R = euler_to_dcm(roll, pitch, yaw)
    return (
        R[0][0] * u + R[0][1] * v + R[0][2] * w,
        R[1][0] * u + R[1][1] * v + R[1][2] * w,
        R[2][0] * u + R[2][1] * v + R[2][2] * w,
    )


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Kinematic state of the vehicle at vehicle time ``t_s``.

    Position and velocity are NED, relative to the vehicle's local origin; the body velocity
    (u, v, w) of the thesis models is derived from them and the attitude.
    """

    t_s: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    p_rad_s: float = 0.0
    q_rad_s: float = 0.0
    r_rad_s: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    vz_m_s: float = 0.0

    @property
    def body_velocity(self) -> tuple[float, float, float]:
        """(u, v, w) [m/s] in the FRD body frame."""
        return ned_to_body(self.roll_rad, self.pitch_rad, self.yaw_rad, self.vx_m_s, self.vy_m_s, self.vz_m_s)

    @property
    def tilt_rad(self) -> float:
        """Angle between body z and NED down [rad]."""
        c = math.cos(self.roll_rad) * math.cos(self.pitch_rad)
        return math.acos(max(-1.0, min(1.0, c)))

    def is_finite(self) -> bool:
        return all(math.isfinite(getattr(self, f)) for f in self.__slots__)  # type: ignore[attr-defined]
