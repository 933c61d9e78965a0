"""Identified ANT-X model wrapped in nonlinear rigid-body kinematics.

Thesis section 3 models (per axis, around hover, body axes FRD, w positive down) with their
linearised gravity terms -g*theta, +g*phi replaced by the exact projection of gravity into the
body frame, and the Coriolis terms of body-axis translational dynamics added::

    u' = X_u u_a + X_q q + X_d d_pitch - g*2(qx qz - qw qy)        + r v - q w
    v' = Y_v v_a + Y_p p + Y_d d_roll  + g*2(qy qz + qw qx)        + p w - r u
    w' = Z_w w_a + Z_d T               + g*(qw^2 - qx^2 - qy^2 + qz^2) + q u - p v
    p' = L_v v_a + L_p p + L_d d_roll
    q' = M_u u_a + M_q q + M_d d_pitch
    r' = N_r r + N_d d_yaw

(u_a, v_a, w_a: air-relative body velocity; T: absolute normalized thrust, so Z_d*T_hover = -g.)
Gyroscopic coupling is not modelled: the thesis models are decoupled and give no inertias.
Attitude is a unit quaternion (Hamilton, body-to-NED), position NED. Actuators are first-order
lags (exact discretisation); the rigid body (``rigid_body``: gravity, Coriolis, R(q) [u v w],
quaternion kinematics) is integrated with classic RK4 over one fixed step with the actuator
outputs held (``rigid_body.rk4_step``, the plant supplying its body accelerations as a closure
over the held inputs; ``Plant._integrate`` is that step with the antx accelerations written into
its stages, bit for bit). Written in plain float arithmetic, not numpy: at this size (13 states)
numpy's per-call overhead would dominate (the emulator runs it at >= 250 Hz).

A PX4-like body-rate loop (src/lib/rate_control: P, I with anti-windup, D on the measured
angular acceleration, output clipped to [-1, 1]) closes the loop for body-rate setpoints.
Ground contact: the vehicle rests on z = ground_z_m while thrust does not exceed its weight.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field, replace

from ..geometry import euler_to_quat, quat_rotate, quat_rotate_inv, quat_to_euler, wrap_pi
from ..model import Model
from ..model.allocation import QUADX_10040, allocation_matrix, mix
from ..state import VehicleState
from .rigid_body import Accel

__all__ = ["NoiseParams", "Plant", "PlantParams", "PlantState", "RateGains", "RateLoop", "measure"]


@dataclass(frozen=True)
class RateGains:
    """PX4 MC_*RATE_{P,I,D} (and K = 1); defaults are PX4's multicopter defaults."""

    p: float
    i: float
    d: float
    int_lim: float = 0.3


@dataclass(frozen=True)
class PlantParams:
    dt_s: float = 1.0 / 250.0                 # physics step [s]
    actuator_tau_s: float = 0.03              # torque/thrust first-order lag [s]
    roll_rate: RateGains = field(default_factory=lambda: RateGains(0.15, 0.2, 0.003))
    pitch_rate: RateGains = field(default_factory=lambda: RateGains(0.15, 0.2, 0.003))
    yaw_rate: RateGains = field(default_factory=lambda: RateGains(0.2, 0.1, 0.0))
    ground_z_m: float = 0.0                   # NED z of the ground [m]


@dataclass(frozen=True)
class NoiseParams:
    """1-sigma noise on reported telemetry (white, seeded by the caller's RNG)."""

    attitude_rad: float = 0.002
    rate_rad_s: float = 0.005
    position_m: float = 0.01
    velocity_m_s: float = 0.01


@dataclass
class PlantState:
    steps: int = 0                  # fixed steps taken; t_s = steps * dt (no float drift)
    t_s: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    u: float = 0.0
    v: float = 0.0
    w: float = 0.0
    p: float = 0.0
    q: float = 0.0
    r: float = 0.0
    qw: float = 1.0
    qx: float = 0.0
    qy: float = 0.0
    qz: float = 0.0
    # actuator outputs (lagged): normalized torques and absolute thrust
    a_roll: float = 0.0
    a_pitch: float = 0.0
    a_yaw: float = 0.0
    a_thrust: float = 0.0
    landed: bool = True

    def copy(self) -> "PlantState":
        return replace(self)


class RateLoop:
    """PX4-like body-rate controller (src/lib/rate_control/rate_control.cpp, K = 1)."""

    def __init__(self, gains: tuple[RateGains, RateGains, RateGains]) -> None:
        self.gains = gains
        self.integral = [0.0, 0.0, 0.0]
        self._prev_rate: tuple[float, float, float] | None = None

    @property
    def gains(self) -> tuple[RateGains, RateGains, RateGains]:
        return self._gains

    @gains.setter
    def gains(self, gains: tuple[RateGains, RateGains, RateGains]) -> None:
        self._gains = gains
        self._k = tuple((g.p, g.i, g.d, g.int_lim) for g in gains)   # read per step

    def reset(self) -> None:
        self.integral = [0.0, 0.0, 0.0]
        self._prev_rate = None

    def update(self, rate: tuple[float, float, float], sp: tuple[float, float, float],
               dt: float, landed: bool) -> tuple[float, float, float]:
        prev = self._prev_rate or rate
        self._prev_rate = rate
        integ = self.integral
        if landed:          # no integration on the ground: only the outputs (_rate_axis)
            kr, kp, ky = self._k
            o0, integ[0] = _rate_axis(kr, sp[0] - rate[0], (rate[0] - prev[0]) / dt, integ[0], dt, landed)
            o1, integ[1] = _rate_axis(kp, sp[1] - rate[1], (rate[1] - prev[1]) / dt, integ[1], dt, landed)
            o2, integ[2] = _rate_axis(ky, sp[2] - rate[2], (rate[2] - prev[2]) / dt, integ[2], dt, landed)
            return o0, o1, o2
        # in the air: ``_rate_axis`` of each axis written out (the same expressions, min/max as
        # the comparisons they make), the emulator runs it every physics step
        (gp0, gi0, gd0, lim0), (gp1, gi1, gd1, lim1), (gp2, gi2, gd2, lim2) = self._k
        r0, r1, r2 = rate
        i0, i1, i2 = integ
        err = sp[0] - r0
        u = gp0 * err + i0 - gd0 * ((r0 - prev[0]) / dt)
        m = u if u < 1.0 else 1.0
        o0 = m if m > -1.0 else -1.0
        if not ((u >= 1.0 and err > 0) or (u <= -1.0 and err < 0)):
            i_factor = max(0.0, 1.0 - (err / _I_ERR_SCALE) ** 2)
            integ[0] = max(-lim0, min(lim0, i0 + i_factor * gi0 * err * dt))
        err = sp[1] - r1
        u = gp1 * err + i1 - gd1 * ((r1 - prev[1]) / dt)
        m = u if u < 1.0 else 1.0
        o1 = m if m > -1.0 else -1.0
        if not ((u >= 1.0 and err > 0) or (u <= -1.0 and err < 0)):
            i_factor = max(0.0, 1.0 - (err / _I_ERR_SCALE) ** 2)
            integ[1] = max(-lim1, min(lim1, i1 + i_factor * gi1 * err * dt))
        err = sp[2] - r2
        u = gp2 * err + i2 - gd2 * ((r2 - prev[2]) / dt)
        m = u if u < 1.0 else 1.0
        o2 = m if m > -1.0 else -1.0
        if not ((u >= 1.0 and err > 0) or (u <= -1.0 and err < 0)):
            i_factor = max(0.0, 1.0 - (err / _I_ERR_SCALE) ** 2)
            integ[2] = max(-lim2, min(lim2, i2 + i_factor * gi2 * err * dt))
        return o0, o1, o2


_I_ERR_SCALE = math.radians(400.0)      # PX4's i_factor: integral attenuated for large errors


def _rate_axis(k: tuple[float, float, float, float], err: float, accel: float, integral: float,
               dt: float, landed: bool) -> tuple[float, float]:
    """One axis of ``RateLoop.update``: (output in [-1, 1], new integral). ``k`` = (P, I, D,
    integral limit), ``err`` = setpoint - rate, ``accel`` the measured angular acceleration."""
    gp, gi, gd, lim = k
    u = gp * err + integral - gd * accel
    out = max(-1.0, min(1.0, u))
    # PX4: integrate (in the air) only while not saturated in the direction of the error
    if not landed and not ((u >= 1.0 and err > 0) or (u <= -1.0 and err < 0)):
        # PX4 attenuates the I gain for large errors (i_factor); kept as PX4 does
        i_factor = max(0.0, 1.0 - (err / _I_ERR_SCALE) ** 2)
        integral = max(-lim, min(lim, integral + i_factor * gi * err * dt))
    return out, integral


#: Nominal quad-X allocation for the ANT-X's motor outputs (the thesis gives no geometry: PX4's
#: square X of airframe 10040, which only fixes signs and PX4's normalization).
_ANTX_MIX = tuple(tuple(float(x) for x in row) for row in allocation_matrix(QUADX_10040))


class Plant:
    """The identified vehicle. ``step_*`` advance one fixed step of ``params.dt_s``."""

    kind = "antx"

    def __init__(self, model: Model, params: PlantParams | None = None,
                 state: PlantState | None = None) -> None:
        self.model = model
        self.params = params or PlantParams()
        self.state = state.copy() if state is not None else PlantState(z=self.params.ground_z_m)
        self.rate_loop = RateLoop((self.params.roll_rate, self.params.pitch_rate, self.params.yaw_rate))
        v = model.values()
        self._c = (v["X_u"], v["X_q"], v["X_d"], v["M_u"], v["M_q"], v["M_d"],
                   v["Y_v"], v["Y_p"], v["Y_d"], v["L_v"], v["L_p"], v["L_d"],
                   v["N_r"], v["N_d"], v["Z_w"], v["Z_d"], model.g)
        self._lag = 1.0 - math.exp(-self.params.dt_s / self.params.actuator_tau_s)
        self.hover_thrust = model.hover_thrust
        self.g = model.g
        self.command = (0.0, 0.0, 0.0, 0.0)   # last (roll, pitch, yaw, thrust), clipped
        self._mixed_cmd: tuple[float, float, float, float] | None = None
        self._mixed: tuple[float, ...] = ()

    def motor_outputs(self) -> tuple[float, ...]:
        """Motor commands in [0, 1]: the last commanded torques/thrust (before the actuator lag)
        through PX4's allocation of a nominal quad-X (``allocation.QUADX_10040``)."""
        cmd = self.command
        if cmd is not self._mixed_cmd:      # mixed once per command (each step sets a new one)
            self._mixed_cmd = cmd
            self._mixed = mix(_ANTX_MIX, *cmd)
        return self._mixed

    # ------------------------------------------------------------------ inputs

    def step_torque(self, roll: float, pitch: float, yaw: float, thrust: float,
                    wind_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Normalized torques in [-1, 1] and thrust in [0, 1] (PX4 actuator controls)."""
        # _clip1 written out (the same comparisons)
        self._step(-1.0 if roll < -1.0 else (1.0 if roll > 1.0 else roll),
                   -1.0 if pitch < -1.0 else (1.0 if pitch > 1.0 else pitch),
                   -1.0 if yaw < -1.0 else (1.0 if yaw > 1.0 else yaw), min(1.0, max(0.0, thrust)), wind_ned)

    def step_rates(self, p_sp: float, q_sp: float, r_sp: float, thrust: float,
                   wind_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[float, float, float]:
        """Body-rate setpoints [rad/s] through the PX4-like rate loop; returns its torques."""
        s = self.state
        tr, tp, ty = self.rate_loop.update((s.p, s.q, s.r), (p_sp, q_sp, r_sp), self.params.dt_s, s.landed)
        # step_torque(tr, tp, ty, thrust, wind_ned) written out
        self._step(-1.0 if tr < -1.0 else (1.0 if tr > 1.0 else tr),
                   -1.0 if tp < -1.0 else (1.0 if tp > 1.0 else tp),
                   -1.0 if ty < -1.0 else (1.0 if ty > 1.0 else ty), min(1.0, max(0.0, thrust)), wind_ned)
        return tr, tp, ty

    # ------------------------------------------------------------------ dynamics

    #: SIH-style clamp of the body rates after each step [rad/s] (None: no clamp).
    _rate_limit: float | None = None

    def _actuate(self, roll: float, pitch: float, yaw: float,
                 thrust: float) -> tuple[float, float, float, float]:
        """Advance the actuators one step; returns what ``_accel`` holds over the step: the
        lagged normalized torques and absolute thrust."""
        s, k = self.state, self._lag
        s.a_roll += (roll - s.a_roll) * k
        s.a_pitch += (pitch - s.a_pitch) * k
        s.a_yaw += (yaw - s.a_yaw) * k
        s.a_thrust += (thrust - s.a_thrust) * k
        return (s.a_roll, s.a_pitch, s.a_yaw, s.a_thrust)

    def _grounded(self, act: tuple[float, float, float, float]) -> bool:
        """Whether the thrust in ``act`` does not lift the weight."""
        return self._c[15] * act[3] + self._c[16] >= 0.0

    def _accel(self, act: tuple[float, float, float, float],
               wb: tuple[float, float, float]) -> Accel:
        """The body accelerations over one step (``rigid_body.Accel``): the identified model's
        terms with the actuator outputs ``act`` and the body-frame wind ``wb`` held."""
        (Xu, Xq, Xd, Mu, Mq, Md, Yv, Yp, Yd, Lv, Lp, Ld, Nr, Nd, Zw, Zd, _) = self._c
        dr, dp, dy, T = act
        xd, yd, zd, ld, md, nd = Xd * dp, Yd * dr, Zd * T, Ld * dr, Md * dp, Nd * dy
        wu, wv, ww = wb

        def acc(u: float, v: float, w: float, p: float, q: float,
                r: float) -> tuple[float, float, float, float, float, float]:
            ua, va, wa = u - wu, v - wv, w - ww
            return (Xu * ua + Xq * q + xd, Yv * va + Yp * p + yd, Zw * wa + zd,
                    Lv * va + Lp * p + ld, Mu * ua + Mq * q + md, Nr * r + nd)

        return acc

    def _integrate(self, act: tuple[float, float, float, float], wb: tuple[float, float, float],
                   dt: float) -> tuple[float, ...]:
        """The state after one RK4 step of ``dt`` with ``act`` and ``wb`` held:
        ``rigid_body.rk4_step(state, self._accel(act, wb), dt, self.g)`` bit for bit, with this
        plant's accelerations written into the stages (the same expressions; no closure, no
        calls: the emulator runs it every physics step; tests/test_emulator_perf_plant.py).
        ``QuadXPlant`` integrates through ``rk4_step`` itself."""
        s = self.state
        (Xu, Xq, Xd, Mu, Mq, Md, Yv, Yp, Yd, Lv, Lp, Ld, Nr, Nd, Zw, Zd, _) = self._c
        dr, dp, dy, T = act
        xd, yd, zd, ld, md, nd = Xd * dp, Yd * dr, Zd * T, Ld * dr, Md * dp, Nd * dy
        wu, wv, ww = wb
        g = self.g
        x0, y0, z0, u0, v0, w0, p0, q0, r0 = s.x, s.y, s.z, s.u, s.v, s.w, s.p, s.q, s.r
        a0, b0, c0, d0 = s.qw, s.qx, s.qy, s.qz
        h, d6 = 0.5 * dt, dt / 6.0
        g2 = g * 2.0
        ua, va, wa = u0 - wu, v0 - wv, w0 - ww
        ax, ay, az = Xu * ua + Xq * q0 + xd, Yv * va + Yp * p0 + yd, Zw * wa + zd
        p1, q1, r1 = Lv * va + Lp * p0 + ld, Mu * ua + Mq * q0 + md, Nr * r0 + nd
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
        ua, va, wa = us - wu, vs - wv, ws - ww
        ax, ay, az = Xu * ua + Xq * qs + xd, Yv * va + Yp * ps + yd, Zw * wa + zd
        p2, q2, r2 = Lv * va + Lp * ps + ld, Mu * ua + Mq * qs + md, Nr * rs + nd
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
        ua, va, wa = us - wu, vs - wv, ws - ww
        ax, ay, az = Xu * ua + Xq * qs + xd, Yv * va + Yp * ps + yd, Zw * wa + zd
        p3, q3, r3 = Lv * va + Lp * ps + ld, Mu * ua + Mq * qs + md, Nr * rs + nd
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
        ua, va, wa = us - wu, vs - wv, ws - ww
        ax, ay, az = Xu * ua + Xq * qs + xd, Yv * va + Yp * ps + yd, Zw * wa + zd
        p4, q4, r4 = Lv * va + Lp * ps + ld, Mu * ua + Mq * qs + md, Nr * rs + nd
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

    def _step(self, roll: float, pitch: float, yaw: float, thrust: float,
              wind_ned: tuple[float, float, float]) -> None:
        s, dt = self.state, self.params.dt_s
        self.command = (roll, pitch, yaw, thrust)
        act = self._actuate(roll, pitch, yaw, thrust)
        ground = self.params.ground_z_m
        if s.landed:
            if self._grounded(act):  # thrust does not lift the weight: stays put
                s.u = s.v = s.w = s.p = s.q = s.r = 0.0
                s.z = ground
                s.steps += 1
                s.t_s = s.steps * dt
                return
            s.landed = False
        wb = (0.0, 0.0, 0.0) if wind_ned == (0.0, 0.0, 0.0) else self._wind_body(wind_ned)
        (s.x, s.y, s.z, s.u, s.v, s.w, p, q, r, qw, qx, qy, qz) = self._integrate(act, wb, dt)
        n = math.sqrt(qw ** 2 + qx ** 2 + qy ** 2 + qz ** 2)
        lim = self._rate_limit
        if lim is None:
            s.p, s.q, s.r = p, q, r
        else:
            s.p = max(-lim, min(lim, p))
            s.q = max(-lim, min(lim, q))
            s.r = max(-lim, min(lim, r))
        s.qw, s.qx, s.qy, s.qz = qw / n, qx / n, qy / n, qz / n
        s.steps += 1
        s.t_s = s.steps * dt
        if s.z >= ground:
            # touchdown: stop on the ground, level, keep heading
            s.z = ground
            _, _, yaw_now = self.euler()
            s.qw, s.qx, s.qy, s.qz = math.cos(yaw_now / 2), 0.0, 0.0, math.sin(yaw_now / 2)
            s.u = s.v = s.w = s.p = s.q = s.r = 0.0
            if self._grounded(act):
                s.landed = True
                self.rate_loop.reset()

    def _wind_body(self, wind_ned: tuple[float, float, float]) -> tuple[float, float, float]:
        if wind_ned == (0.0, 0.0, 0.0):
            return (0.0, 0.0, 0.0)
        s = self.state
        return quat_rotate_inv((s.qw, s.qx, s.qy, s.qz), wind_ned)

    # ------------------------------------------------------------------ outputs

    def euler(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) [rad], ZYX."""
        s = self.state
        return quat_to_euler(s.qw, s.qx, s.qy, s.qz)

    def ned_velocity(self) -> tuple[float, float, float]:
        s = self.state
        return quat_rotate((s.qw, s.qx, s.qy, s.qz), (s.u, s.v, s.w))

    def set_attitude(self, roll: float, pitch: float, yaw: float) -> None:
        s = self.state
        s.qw, s.qx, s.qy, s.qz = euler_to_quat(roll, pitch, yaw)

    def set_hover(self, altitude_m: float, yaw: float = 0.0) -> None:
        """Put the vehicle in trimmed hover ``altitude_m`` above the ground (for tests)."""
        s = self.state
        s.z = self.params.ground_z_m - altitude_m
        s.u = s.v = s.w = s.p = s.q = s.r = 0.0
        s.a_roll = s.a_pitch = s.a_yaw = 0.0
        s.a_thrust = self.hover_thrust
        self.command = (0.0, 0.0, 0.0, self.hover_thrust)
        s.landed = False
        self.set_attitude(0.0, 0.0, yaw)
        self.rate_loop.reset()

    def vehicle_state(self) -> VehicleState:
        s = self.state
        w, x, y, z = s.qw, s.qx, s.qy, s.qz
        # euler() and ned_velocity() written out (geometry.quat_to_euler, quat_rotate: the same
        # expressions), once per physics step
        roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        u, v, wb = s.u, s.v, s.w
        x2, y2, z2 = x + x, y + y, z + z
        xx, yy, zz = x * x2, y * y2, z * z2
        xy, xz, yz = x * y2, x * z2, y * z2
        wx, wy, wz = w * x2, w * y2, w * z2
        return VehicleState(s.t_s, roll, pitch, yaw, s.p, s.q, s.r, s.x, s.y, s.z,
                            (1.0 - (yy + zz)) * u + (xy - wz) * v + (xz + wy) * wb,
                            (xy + wz) * u + (1.0 - (xx + zz)) * v + (yz - wx) * wb,
                            (xz - wy) * u + (yz + wx) * v + (1.0 - (xx + yy)) * wb)


def measure(truth: VehicleState, rng: random.Random, noise: NoiseParams) -> VehicleState:
    """Telemetry as a sensor/estimator would report it: truth plus seeded white noise.

    Twelve ``rng.gauss(0, sigma)`` draws, in this order: yaw, roll, pitch, p, q, r, x, y, z,
    vx, vy, vz (``_normals`` draws them as ``gauss`` would, in one call).
    """
    ga, gr, gp, gv = noise.attitude_rad, noise.rate_rad_s, noise.position_m, noise.velocity_m_s
    if rng.gauss_next is None:
        # no cached variate (the emulator's case: its RNG draws twelve at a time): six whole
        # Box-Muller pairs, ``_normals``'s loop written out
        rnd = rng.random
        cos, sin, log, sqrt = math.cos, math.sin, math.log, math.sqrt
        x2pi = rnd() * _TWOPI
        g2rad = sqrt(-2.0 * log(1.0 - rnd()))
        n_yaw, n_roll = cos(x2pi) * g2rad, sin(x2pi) * g2rad
        x2pi = rnd() * _TWOPI
        g2rad = sqrt(-2.0 * log(1.0 - rnd()))
        n_pitch, n_p = cos(x2pi) * g2rad, sin(x2pi) * g2rad
        x2pi = rnd() * _TWOPI
        g2rad = sqrt(-2.0 * log(1.0 - rnd()))
        n_q, n_r = cos(x2pi) * g2rad, sin(x2pi) * g2rad
        x2pi = rnd() * _TWOPI
        g2rad = sqrt(-2.0 * log(1.0 - rnd()))
        n_x, n_y = cos(x2pi) * g2rad, sin(x2pi) * g2rad
        x2pi = rnd() * _TWOPI
        g2rad = sqrt(-2.0 * log(1.0 - rnd()))
        n_z, n_vx = cos(x2pi) * g2rad, sin(x2pi) * g2rad
        x2pi = rnd() * _TWOPI
        g2rad = sqrt(-2.0 * log(1.0 - rnd()))
        n_vy, n_vz = cos(x2pi) * g2rad, sin(x2pi) * g2rad
    else:
        (n_yaw, n_roll, n_pitch, n_p, n_q, n_r, n_x, n_y, n_z, n_vx, n_vy, n_vz) = _normals(rng, 12)
    # 0.0 + z * sigma: gauss's own mu + z * sigma
    yaw = wrap_pi(truth.yaw_rad + (0.0 + n_yaw * ga))
    return VehicleState(
        truth.t_s,
        truth.roll_rad + (0.0 + n_roll * ga), truth.pitch_rad + (0.0 + n_pitch * ga), yaw,
        truth.p_rad_s + (0.0 + n_p * gr), truth.q_rad_s + (0.0 + n_q * gr), truth.r_rad_s + (0.0 + n_r * gr),
        truth.x_m + (0.0 + n_x * gp), truth.y_m + (0.0 + n_y * gp), truth.z_m + (0.0 + n_z * gp),
        truth.vx_m_s + (0.0 + n_vx * gv), truth.vy_m_s + (0.0 + n_vy * gv), truth.vz_m_s + (0.0 + n_vz * gv),
    )


_TWOPI = 2.0 * math.pi


def _normals(rng: random.Random, n: int) -> list[float]:
    """``n`` standard normal variates exactly as ``n`` successive ``rng.gauss()`` calls draw
    them, leaving ``rng`` as they would (its cached ``gauss_next`` included).

    Written out because ``gauss`` is Python-level code, one call per variate; this is the same
    Box-Muller pairs of CPython's ``random.Random.gauss`` (the sine half of each pair is the
    next variate), in one call.
    """
    out: list[float] = []
    z = rng.gauss_next
    rng.gauss_next = None
    if z is not None:
        out.append(z)
    rnd = rng.random
    cos, sin, log, sqrt = math.cos, math.sin, math.log, math.sqrt
    while len(out) < n:
        x2pi = rnd() * _TWOPI
        g2rad = sqrt(-2.0 * log(1.0 - rnd()))
        out.append(cos(x2pi) * g2rad)
        out.append(sin(x2pi) * g2rad)
    if len(out) > n:
        rng.gauss_next = out.pop()
    return out


def _clip1(x: float) -> float:
    return -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)
