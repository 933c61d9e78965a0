"""Baseline law: a PX4-like multicopter cascade computed in the daemon. Needs no model. Pure.

The thesis identified the ANT-X while its baseline autopilot held it and injected the excitation
on top (section 3); this is that baseline for any PX4 quad: take-off, climb, holds, and
identification flights on a vehicle not yet identified. It is PX4's own cascade with PX4's
defaults (PX4 v1.14-v1.16 ``mc_pos_control`` PositionControl and ``mc_att_control``
AttitudeControl), so it is as stable as PX4's position mode on any vehicle whose rate loop PX4
flies: its output goes into that same rate loop.

Per tick (NED world frame)::

    vel_sp = ref (heading frame u, v; w down) + [MPC_XY_P, MPC_XY_P, MPC_Z_P] (hold - pos)
             (position feedback off during the excitation), limited to the velocity limits
    acc_sp = P (vel_sp - vel) + I int(...) - D vel_dot        (MPC_*_VEL_{P,I,D}_ACC)
    body_z = normalize(-acc_x, -acc_y, g), tilt-limited       (PositionControl::_accelerationControl)
    thrust = T_hover (g - acc_z) / g / body_z.z               (hover-thrust scaling, projected)
    q_sp   = attitude with body z axis body_z and the yaw setpoint (bodyzToAttitude)
    rates  = MC_*_P * 2 imag(q^-1 q_sp), yaw de-prioritised by MC_YAW_WEIGHT (AttitudeControl)

Anti-windup as PX4: vertical integrator frozen while the thrust is at a limit in the direction
of the error, |I_z| <= g; horizontal tracking anti-windup (Rundqwist) with gain 2 / P on the
part of the acceleration the tilt limit removed. ``vel_dot``: the numerical velocity derivative
through a first-order low-pass at MPC_VELD_LP. Not modelled: PX4's newer attitude reference
model (MC_REF_W_N, PX4 main after v1.16, which also lowered MC_ROLL_P to 4), the yaw setpoint
slew limit, the hover-thrust estimator (the vertical integrator absorbs a wrong hover thrust).

Interface as :class:`antx_offboard.control.ndi.Controller`: ``initial_state(vehicle, hold,
thrust=None)``, ``step(state, vehicle, ref, inj, dt, hold, excite) -> (state, ControlOutput)``,
never raises; the output is always the rates stage (:class:`RatesCommand`); the injection is
added to the rate setpoints and the thrust before the final clip. ``ControlOutput.status`` is
a :class:`ControllerStatus` with ``law="baseline"``: the same ``/reference`` and ``/controller``
records as the NDI, with the baseline's analogues (velocity commands, attitude setpoint as Euler
angles, acceleration setpoint as nu_u/nu_v/nu_w, the velocity integrators) and 0.0 where it has
none.
"""

# ruff: noqa: FURB136

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from ..config import BaselineGains, ControllerConfig
from ..geometry import (
    cross,
    dcm_to_quat,
    euler_to_quat,
    ned_to_body,
    norm,
    qcanon,
    qconj,
    qmul,
    quat_between,
    quat_body_z,
    quat_to_euler,
    wrap_pi,
)
from ..state import VehicleState, fast_init
from .law import ControlLaw, clamp_dt, inputs_finite
from .stages import limit_velocity
from .types import (
    ControllerStatus,
    ControlOutput,
    HoldPoint,
    Injection,
    RatesCommand,
    Reference,
)

__all__ = ["BaselineController", "BaselineState"]

#: PX4 CONSTANTS_ONE_G [m/s^2]
G = 9.80665


@fast_init
@dataclass(frozen=True, slots=True)
class BaselineState:
    """What the baseline remembers between ticks.

    ``i_n, i_e, i_d`` [m/s^2]: velocity integrators (PX4 ``_vel_int``, already times the I gain);
    ``vn_prev, ve_prev, vd_prev`` [m/s]: last velocity (numerical derivative);
    ``an_f, ae_f, ad_f`` [m/s^2]: low-passed velocity derivative; ``last_thrust``; ``ticks``.
    """

    i_n: float = 0.0
    i_e: float = 0.0
    i_d: float = 0.0
    vn_prev: float = 0.0
    ve_prev: float = 0.0
    vd_prev: float = 0.0
    an_f: float = 0.0
    ae_f: float = 0.0
    ad_f: float = 0.0
    last_thrust: float = 0.0
    ticks: int = 0

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def body_z_to_attitude(bz: tuple[float, float, float], yaw: float) -> tuple[float, ...]:
    """Attitude quaternion with body z axis ``bz`` (unit, NED) and heading ``yaw`` [rad]
    (PX4 ControlMath::bodyzToAttitude)."""
    yc = (-math.sin(yaw), math.cos(yaw), 0.0)
    bx = cross(yc, bz)
    if bz[2] < 0.0:  # upside down: keep the heading sense
        bx = (-bx[0], -bx[1], -bx[2])
    n = norm(bx)
    if n < 1e-9:
        bx = (1.0, 0.0, 0.0)
    else:
        bx = (bx[0] / n, bx[1] / n, bx[2] / n)
    by = cross(bz, bx)
    r = ((bx[0], by[0], bz[0]), (bx[1], by[1], bz[1]), (bx[2], by[2], bz[2]))
    return dcm_to_quat(r)


def attitude_rates(q, qd, gains: tuple[float, float, float], yaw_weight: float):
    """PX4 AttitudeControl::update: body-rate setpoint [rad/s] from attitude ``q`` to ``qd``,
    reduced attitude first (tilt), yaw scaled by ``yaw_weight`` with the yaw gain compensated."""
    e_z, e_z_d = quat_body_z(q), quat_body_z(qd)
    qd_red = quat_between(e_z, e_z_d)
    if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
        qd_red = qd
    else:
        qd_red = qmul(qd_red, q)
    q_mix = qcanon(qmul(qconj(qd_red), qd))
    w = max(-1.0, min(1.0, q_mix[0]))
    z = max(-1.0, min(1.0, q_mix[3]))
    qd2 = qmul(qd_red, (math.cos(yaw_weight * math.acos(w)), 0.0, 0.0,
                        math.sin(yaw_weight * math.asin(z))))
    qe = qcanon(qmul(qconj(q), qd2))
    kyaw = gains[2] / yaw_weight if yaw_weight > 1e-4 else gains[2]
    return 2.0 * qe[1] * gains[0], 2.0 * qe[2] * gains[1], 2.0 * qe[3] * kyaw


class BaselineController(ControlLaw[BaselineState]):
    """The PX4-like cascade (see the module docstring).

    ``config``: the controller section (``config.baseline`` gains, ``config.limits`` shared with
    the NDI: tilt, rates, thrust and velocity limits, the smaller of PX4's and ours applies);
    ``hover_thrust``: normalized hover thrust (MPC_THR_HOVER); ``gains``: overrides
    ``config.baseline`` (e.g. ``BaselineGains.from_params(config.baseline, vehicle_params)``).
    """

    law = "baseline"
    output = "rates"

    def __init__(
        self,
        config: ControllerConfig,
        hover_thrust: float,
        gains: BaselineGains | None = None,
    ) -> None:
        if not (math.isfinite(hover_thrust) and 0.0 < hover_thrust < 1.0):
            raise ValueError(f"hover_thrust must be in (0, 1), got {hover_thrust!r}")
        g = gains if gains is not None else config.baseline
        lim = config.limits
        self.config = config
        self.gains = g
        self.hover_thrust = float(hover_thrust)
        #: nothing to tell the operator (interface of ndi.Controller)
        self.notes: list[str] = []
        self._tilt = min(math.radians(g.tilt_max_deg), lim.max_tilt_rad)
        self._rmax = (
            min(math.radians(g.roll_rate_max_deg_s), lim.max_rate_rad_s),
            min(math.radians(g.pitch_rate_max_deg_s), lim.max_rate_rad_s),
            min(math.radians(g.yaw_rate_max_deg_s), lim.max_yaw_rate_rad_s),
        )
        self._t_min, self._t_max = lim.thrust_min, lim.thrust_max
        self._vxy_max = lim.max_velocity_m_s
        self._vz_max = lim.max_vertical_velocity_m_s
        self._att_p = (g.roll_p, g.pitch_p, g.yaw_p)

    # ------------------------------------------------------------------ lifecycle

    def initial_state(
        self, vehicle: VehicleState, hold: HoldPoint | None = None, thrust: float | None = None
    ) -> BaselineState:
        """Start bumpless from ``vehicle``: the horizontal integrators hold the current tilt
        (its acceleration), the vertical one gives ``thrust`` (default: the hover thrust at
        the current tilt), the derivative filter at rest."""
        phi, th = vehicle.roll_rad, vehicle.pitch_rad
        q = euler_to_quat(phi, th, vehicle.yaw_rad)
        bz = quat_body_z(q)
        bzz = bz[2] if bz[2] > 0.1 else 0.1
        i_n, i_e = -G * bz[0] / bzz, -G * bz[1] / bzz
        h = self.hover_thrust
        i_d = 0.0
        if thrust is not None:
            i_d = G - thrust * bzz * G / h
            i_d = G if i_d > G else (-G if i_d < -G else i_d)
        return BaselineState(
            i_n=i_n,
            i_e=i_e,
            i_d=i_d,
            vn_prev=vehicle.vx_m_s,
            ve_prev=vehicle.vy_m_s,
            vd_prev=vehicle.vz_m_s,
            last_thrust=thrust if thrust is not None else h * 1.0,
        )

    # ------------------------------------------------------------------ the tick

    def _step(
        self,
        st: BaselineState,
        veh: VehicleState,
        ref: Reference,
        inj: Injection,
        dt: float,
        hold: HoldPoint,
        excite: bool,
    ) -> tuple[BaselineState, ControlOutput]:
        if not inputs_finite(veh, ref, inj, hold, dt):
            return st, self._bad_input(st, veh, ref, inj, dt, hold)
        g = self.gains
        dt, dt_clamped = clamp_dt(dt)
        phi, th, psi = veh.roll_rad, veh.pitch_rad, veh.yaw_rad
        vn, ve, vd = veh.vx_m_s, veh.vy_m_s, veh.vz_m_s
        cpsi, spsi = math.cos(psi), math.sin(psi)

        # ---- velocity setpoint: reference (heading frame) + position P, limited
        sn = cpsi * ref.u_m_s - spsi * ref.v_m_s
        se = spsi * ref.u_m_s + cpsi * ref.v_m_s
        sd = ref.w_m_s
        if not excite:
            sn += g.xy_p * (hold.x_m - veh.x_m)
            se += g.xy_p * (hold.y_m - veh.y_m)
            sd += g.z_p * (hold.z_m - veh.z_m)
        sn, se, sd, sat_vel = limit_velocity(sn, se, sd, self._vxy_max, self._vz_max)

        # ---- velocity derivative, low-passed (MPC_VELD_LP)
        a_lp = dt / (dt + 1.0 / (2.0 * math.pi * g.vel_deriv_lp_hz))
        an = st.an_f + a_lp * ((vn - st.vn_prev) / dt - st.an_f)
        ae = st.ae_f + a_lp * ((ve - st.ve_prev) / dt - st.ae_f)
        ad = st.ad_f + a_lp * ((vd - st.vd_prev) / dt - st.ad_f)

        # ---- velocity PID -> acceleration setpoint
        en, ee, ed = sn - vn, se - ve, sd - vd
        acc_n = g.xy_vel_p * en + st.i_n - g.xy_vel_d * an
        acc_e = g.xy_vel_p * ee + st.i_e - g.xy_vel_d * ae
        acc_d = g.z_vel_p * ed + st.i_d - g.z_vel_d * ad

        # ---- acceleration -> body z, tilt limit, collective thrust (hover-thrust scaling)
        nz = math.sqrt(acc_n * acc_n + acc_e * acc_e + G * G)
        bz = (-acc_n / nz, -acc_e / nz, G / nz)
        sat_tilt = False
        if bz[2] < math.cos(self._tilt):  # limitTilt about world z
            hxy = math.sqrt(bz[0] * bz[0] + bz[1] * bz[1])
            st_, ct_ = math.sin(self._tilt), math.cos(self._tilt)
            bz = (bz[0] / hxy * st_, bz[1] / hxy * st_, ct_)
            sat_tilt = True
        h = self.hover_thrust
        t_ctrl = h * (G - acc_d) / G / bz[2]
        t_raw = t_ctrl + inj.thrust
        t_min, t_max = self._t_min, self._t_max
        thrust = t_max if t_raw > t_max else (t_min if t_raw < t_min else t_raw)
        sat_thr = thrust != t_raw
        # vertical anti-windup (PX4): at the thrust floor wanting down, at the ceiling wanting up
        ed_i = ed
        if (t_ctrl <= self._t_min and ed >= 0.0) or (t_ctrl >= self._t_max and ed <= 0.0):
            ed_i = 0.0
        # horizontal tracking anti-windup: acceleration achieved after the tilt limit
        t_lim = t_ctrl if t_ctrl > self._t_min else self._t_min
        acc_n_lim = -bz[0] * t_lim * G / h
        acc_e_lim = -bz[1] * t_lim * G / h
        arw = 2.0 / g.xy_vel_p
        en_i = en - arw * (acc_n - acc_n_lim) if sat_tilt else en
        ee_i = ee - arw * (acc_e - acc_e_lim) if sat_tilt else ee

        # ---- attitude setpoint and attitude P -> body rates
        yaw_sp = wrap_pi(hold.yaw_rad + ref.yaw_offset_rad)
        qd = body_z_to_attitude(bz, yaw_sp)
        q = euler_to_quat(phi, th, psi)
        pr, qr, rr = attitude_rates(q, qd, self._att_p, g.yaw_weight)
        o1, o2, o3 = pr + inj.roll, qr + inj.pitch, rr + inj.yaw
        l1, l2, l3 = self._rmax
        y1 = l1 if o1 > l1 else (-l1 if o1 < -l1 else o1)
        y2 = l2 if o2 > l2 else (-l2 if o2 < -l2 else o2)
        y3 = l3 if o3 > l3 else (-l3 if o3 < -l3 else o3)

        # ---- state update
        i_n = st.i_n + en_i * g.xy_vel_i * dt
        i_e = st.i_e + ee_i * g.xy_vel_i * dt
        i_d = st.i_d + ed_i * g.z_vel_i * dt
        i_d = G if i_d > G else (-G if i_d < -G else i_d)
        if not math.isfinite(y1 + y2 + y3 + thrust + i_n + i_e + i_d + an + ae + ad):
            return st, self._fault(st, "non-finite controller output")
        new = BaselineState(
            i_n=i_n,
            i_e=i_e,
            i_d=i_d,
            vn_prev=vn,
            ve_prev=ve,
            vd_prev=vd,
            an_f=an,
            ae_f=ae,
            ad_f=ad,
            last_thrust=thrust,
            ticks=st.ticks + 1,
        )

        # ---- status: the NDI's record with the baseline's analogues
        roll_sp, pitch_sp, _ = quat_to_euler(*qd)
        u, v, w = ned_to_body(phi, th, psi, vn, ve, vd)
        u_c, v_c = cpsi * sn + spsi * se, -spsi * sn + cpsi * se  # heading frame
        nu_u, nu_v = cpsi * acc_n + spsi * acc_e, -spsi * acc_n + cpsi * acc_e
        # positional, in field order: 48 keyword arguments cost ten times as much (bench_control)
        status = ControllerStatus(
            u_c,  # u_cmd_m_s
            v_c,  # v_cmd_m_s
            sd,  # w_cmd_m_s
            u_c,  # u_f_m_s (no command filter: filtered = raw)
            v_c,  # v_f_m_s
            sd,  # w_f_m_s
            u_c,  # u_ref_m_s
            v_c,  # v_ref_m_s
            0.0,  # u_f_dot_m_s2
            0.0,  # v_f_dot_m_s2
            0.0,  # w_f_dot_m_s2
            u,  # u_m_s
            v,  # v_m_s
            w,  # w_m_s
            nu_u,
            nu_v,
            acc_d,  # nu_w
            roll_sp,  # roll_cmd_rad
            pitch_sp,  # pitch_cmd_rad
            roll_sp,  # roll_f_rad
            pitch_sp,  # pitch_f_rad
            yaw_sp,  # yaw_ref_rad
            yaw_sp,  # yaw_f_rad
            rr,  # yaw_rate_cmd_rad_s
            pr,  # nu_roll (nu_roll, nu_pitch: the attitude loop's rate commands [rad/s])
            qr,  # nu_pitch
            0.0,  # nu_yaw
            t_ctrl,  # thrust_ctrl
            cpsi * i_n + spsi * i_e,  # i_u
            -spsi * i_n + cpsi * i_e,  # i_v
            i_d,  # i_w
            0.0,  # i_roll
            0.0,  # i_pitch
            0.0,  # i_yaw_rate
            0.0,  # z_roll
            0.0,  # z_pitch
            sat_vel,  # sat_velocity
            sat_tilt,  # sat_tilt_roll
            sat_tilt,  # sat_tilt_pitch
            y3 != o3,  # sat_yaw_rate_cmd
            y1 != o1,  # sat_roll
            y2 != o2,  # sat_pitch
            y3 != o3,  # sat_yaw
            sat_thr,  # sat_thrust
            dt,  # dt_s
            dt_clamped,
            0.0,  # z_yaw
            "baseline",  # law
        )
        return new, ControlOutput(RatesCommand(y1, y2, y3, thrust), status)
