"""PX4-like multicopter control cascade above the rate loop. Pure, fixed-step, no clock.

What PX4 runs for POSCTL / AUTO.LOITER / AUTO.TAKEOFF / AUTO.LAND and offboard attitude,
velocity and position setpoints, reduced to what the emulator needs:

- ``attitude_control``: PX4 src/modules/mc_att_control/AttitudeControl/AttitudeControl.cpp
  (reduced-attitude tilt priority with yaw weight MC_YAW_WEIGHT, P gains MC_ROLL_P/MC_PITCH_P/
  MC_YAW_P, rate limits MC_*RATE_MAX) -> body-rate setpoint [rad/s].
- ``PositionControl``: PX4 src/modules/mc_pos_control/PositionControl/PositionControl.cpp
  (P position loop MPC_XY_P/MPC_Z_P -> velocity setpoint, limited to MPC_XY_VEL_MAX,
  MPC_Z_VEL_MAX_UP/DN; PID velocity loop MPC_*_VEL_{P,I,D}_ACC -> acceleration setpoint;
  acceleration -> thrust vector with the hover thrust MPC_THR_HOVER and tilt limit
  MPC_TILTMAX_AIR) and ControlMath::bodyzToAttitude (thrust vector + yaw -> attitude).

Quaternions are Hamilton (w, x, y, z), body-to-NED, as in PX4's matrix::Quatf.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..geometry import (
    Quat,
    Vec3,
    cross,
    dcm_to_quat,
    norm,
    qcanon,
    qconj,
    qmul,
    quat_between,
    quat_body_z,
    unit,
)

__all__ = [
    "CascadeGains",
    "PositionControl",
    "attitude_control",
    "quat_from_thrust_yaw",
]


@dataclass(frozen=True)
class CascadeGains:
    """PX4 multicopter defaults (v1.14 parameter metadata). Units SI (rad, m, s)."""

    roll_p: float = 6.5                      # MC_ROLL_P [1/s]
    pitch_p: float = 6.5                     # MC_PITCH_P
    yaw_p: float = 2.8                       # MC_YAW_P
    yaw_weight: float = 0.4                  # MC_YAW_WEIGHT
    roll_rate_max: float = math.radians(220.0)   # MC_ROLLRATE_MAX
    pitch_rate_max: float = math.radians(220.0)  # MC_PITCHRATE_MAX
    yaw_rate_max: float = math.radians(200.0)    # MC_YAWRATE_MAX
    xy_p: float = 0.95                       # MPC_XY_P
    z_p: float = 1.0                         # MPC_Z_P
    xy_vel_p: float = 1.8                    # MPC_XY_VEL_P_ACC
    xy_vel_i: float = 0.4                    # MPC_XY_VEL_I_ACC
    xy_vel_d: float = 0.2                    # MPC_XY_VEL_D_ACC
    z_vel_p: float = 4.0                     # MPC_Z_VEL_P_ACC
    z_vel_i: float = 2.0                     # MPC_Z_VEL_I_ACC
    z_vel_d: float = 0.0                     # MPC_Z_VEL_D_ACC
    xy_vel_max: float = 12.0                 # MPC_XY_VEL_MAX [m/s]
    z_vel_max_up: float = 3.0                # MPC_Z_VEL_MAX_UP
    z_vel_max_dn: float = 1.5                # MPC_Z_VEL_MAX_DN
    tilt_max: float = math.radians(45.0)     # MPC_TILTMAX_AIR
    thr_min: float = 0.12                    # MPC_THR_MIN
    thr_max: float = 1.0                     # MPC_THR_MAX
    hover_thrust: float = 0.5                # MPC_THR_HOVER
    g: float = 9.80665


# --------------------------------------------------------------------------- attitude

def attitude_control(q: Quat, qd: Quat, gains: CascadeGains, yawspeed_ff: float = 0.0) -> Vec3:
    """Body-rate setpoint [rad/s] steering attitude ``q`` to ``qd`` (PX4 AttitudeControl::update)."""
    e_z = quat_body_z(q)
    e_z_d = quat_body_z(qd)
    qd_red = quat_between(e_z, e_z_d)
    if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
        qd_red = qd          # roll or pitch of 180 degrees: use the full attitude
    else:
        qd_red = qmul(qd_red, q)
    q_mix = qcanon(qmul(qconj(qd_red), qd))
    w = max(-1.0, min(1.0, q_mix[0]))
    z = max(-1.0, min(1.0, q_mix[3]))
    yw = gains.yaw_weight
    qd_full = qmul(qd_red, (math.cos(yw * math.acos(w)), 0.0, 0.0, math.sin(yw * math.asin(z))))
    qe = qcanon(qmul(qconj(q), qd_full))
    ex, ey, ez = 2.0 * qe[1], 2.0 * qe[2], 2.0 * qe[3]
    p = gains.roll_p * ex
    r_q = gains.pitch_p * ey
    r = gains.yaw_p * ez
    # yaw rate feed-forward, expressed in body frame (PX4 adds it along the world z axis)
    if yawspeed_ff != 0.0:
        zb = quat_body_z(qconj(q))   # world z in body frame
        p += zb[0] * yawspeed_ff
        r_q += zb[1] * yawspeed_ff
        r += zb[2] * yawspeed_ff
    return (_clip(p, gains.roll_rate_max), _clip(r_q, gains.pitch_rate_max), _clip(r, gains.yaw_rate_max))


def quat_from_thrust_yaw(thr_ned: Vec3, yaw: float) -> tuple[Quat, float]:
    """Attitude whose body -z is along the thrust vector, with heading ``yaw``; and |thrust|.

    PX4 ControlMath::thrustToAttitude / bodyzToAttitude.
    """
    body_z = unit((-thr_ned[0], -thr_ned[1], -thr_ned[2]))
    y_c = (-math.sin(yaw), math.cos(yaw), 0.0)
    body_x = cross(y_c, body_z)
    if body_z[2] < 0.0:
        body_x = (-body_x[0], -body_x[1], -body_x[2])
    if abs(body_z[2]) < 1e-6:
        body_x = (0.0, 0.0, 1.0)
    body_x = unit(body_x)
    body_y = cross(body_z, body_x)
    # R columns = body axes in NED
    R = ((body_x[0], body_y[0], body_z[0]),
         (body_x[1], body_y[1], body_z[1]),
         (body_x[2], body_y[2], body_z[2]))
    return dcm_to_quat(R), norm(thr_ned)


# --------------------------------------------------------------------------- position

class PositionControl:
    """PX4-like position/velocity controller. ``update`` -> (attitude setpoint, thrust [0,1]).

    Setpoint components may be ``None`` (NaN in PX4): a missing position component is not
    controlled (velocity only), a missing velocity component takes the position loop's output.
    """

    def __init__(self, gains: CascadeGains) -> None:
        self.gains = gains
        self.vel_int = [0.0, 0.0, 0.0]
        self._prev_vel: Vec3 | None = None

    def reset(self) -> None:
        self.vel_int = [0.0, 0.0, 0.0]
        self._prev_vel = None

    def update(self, pos: Vec3, vel: Vec3, dt: float,
               pos_sp: tuple[float | None, float | None, float | None],
               vel_sp: tuple[float | None, float | None, float | None],
               yaw_sp: float, vel_max_up: float | None = None,
               vel_max_dn: float | None = None) -> tuple[Quat, float, Vec3]:
        """One control step. Returns (attitude setpoint, normalized thrust, velocity setpoint)."""
        g = self.gains
        up = g.z_vel_max_up if vel_max_up is None else vel_max_up
        dn = g.z_vel_max_dn if vel_max_dn is None else vel_max_dn
        # position loop -> velocity setpoint
        vsp = [0.0, 0.0, 0.0]
        kp = (g.xy_p, g.xy_p, g.z_p)
        for i in range(3):
            ff = vel_sp[i]
            p = pos_sp[i]
            v = ff if ff is not None else 0.0
            if p is not None:
                v += kp[i] * (p - pos[i])
            vsp[i] = v
        # limits: horizontal magnitude, vertical up/down
        hxy = math.hypot(vsp[0], vsp[1])
        if hxy > g.xy_vel_max:
            vsp[0] *= g.xy_vel_max / hxy
            vsp[1] *= g.xy_vel_max / hxy
        vsp[2] = max(-up, min(dn, vsp[2]))
        # velocity loop -> acceleration setpoint (NED)
        prev = self._prev_vel or vel
        self._prev_vel = vel
        vdot = [(vel[i] - prev[i]) / dt for i in range(3)]
        kvp = (g.xy_vel_p, g.xy_vel_p, g.z_vel_p)
        kvi = (g.xy_vel_i, g.xy_vel_i, g.z_vel_i)
        kvd = (g.xy_vel_d, g.xy_vel_d, g.z_vel_d)
        err = [vsp[i] - vel[i] for i in range(3)]
        acc = [kvp[i] * err[i] + self.vel_int[i] - kvd[i] * vdot[i] for i in range(3)]
        # acceleration -> thrust vector (PositionControl::_accelerationControl)
        body_z = unit((-acc[0], -acc[1], g.g))
        body_z = _limit_tilt(body_z, g.tilt_max)
        coll = acc[2] * (g.hover_thrust / g.g) - g.hover_thrust
        coll /= max(1e-3, body_z[2])
        coll = min(coll, -g.thr_min)
        sat_hi = coll < -g.thr_max
        coll = max(coll, -g.thr_max)
        thr = (body_z[0] * coll, body_z[1] * coll, body_z[2] * coll)
        # integrator with anti-windup: freeze vertical when saturated in the error's direction
        for i in range(2):
            self.vel_int[i] = _clip(self.vel_int[i] + kvi[i] * err[i] * dt, g.g)
        at_min = coll >= -g.thr_min - 1e-9
        if not ((sat_hi and err[2] < 0.0) or (at_min and err[2] > 0.0)):
            self.vel_int[2] = _clip(self.vel_int[2] + kvi[2] * err[2] * dt, g.g)
        q_sp, thrust = quat_from_thrust_yaw(thr, yaw_sp)
        return q_sp, min(1.0, thrust), (vsp[0], vsp[1], vsp[2])


def _limit_tilt(body_z: Vec3, tilt_max: float) -> Vec3:
    """ControlMath::limitTilt: rotate body_z towards world up until within ``tilt_max``."""
    dot = max(-1.0, min(1.0, body_z[2]))
    angle = math.acos(dot)
    if angle <= tilt_max:
        return body_z
    rej = (body_z[0], body_z[1], 0.0)
    n = norm(rej)
    if n < 1e-9:
        return (0.0, 0.0, 1.0)
    rej = (rej[0] / n, rej[1] / n, 0.0)
    s, c = math.sin(tilt_max), math.cos(tilt_max)
    return (rej[0] * s, rej[1] * s, c)


def _clip(x: float, lim: float) -> float:
    return -lim if x < -lim else (lim if x > lim else x)
