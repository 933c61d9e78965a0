"""The stages of the NDI law (ANT-X thesis, section 4, eqs. 5-8), as named pure functions.

:meth:`antx_offboard.control.ndi.Controller.step` is these stages in this order, and nothing
else; tests/test_control_stages.py checks each against numbers computed by hand from the thesis
equations and the Table 5 gains. Plain floats in and out (they run in the control tick: no
arrays, no objects built), SI units, NED world frame, FRD body frame, ZYX Euler angles.

1. :func:`velocity_commands`: experiment reference + position hold, velocity limits.
2. :func:`velocity_pseudo_commands`: first-order command filters, errors, PI -> nu_u, nu_v, nu_w
   (eqs. 7-8).
3. :func:`outer_loop_tilt`: eq. 6 on the translational model -> roll and pitch commands.
4. :func:`vertical_thrust`: eq. 6 on the vertical model, gravity projected -> thrust.
5. :func:`second_order_accel`, :func:`attitude_errors`, :func:`yaw_rate_command`: the attitude
   and yaw command filters and their errors; :func:`advance_second_order` steps the filters.
6. :func:`attitude_pseudo_commands` -> :func:`euler_accel_of` (Euler -> body accelerations) ->
   :func:`torque_stage` (eq. 6 on the rotational model), or :func:`euler_rate_commands` ->
   :func:`rate_setpoints` (rates stage ``ideal`` or ``inversion``).
7. :func:`clip_output` (final limits) and :func:`integrator_holds` (conditional integration).

The kinematics (body <-> Euler rates and accelerations, the body velocity) come twice: on the sines and cosines the
tick has already computed (``*_of``), and, for callers with angles, as
:func:`body_rates_to_euler_rates`, :func:`euler_rates_to_body`, :func:`euler_accel_to_body`.
ZYX Euler angles (phi, theta, psi), FRD body rates (p, q, r)::

    p = phi' - sin(theta) psi'
    q = cos(phi) theta' + sin(phi) cos(theta) psi'
    r = -sin(phi) theta' + cos(phi) cos(theta) psi'
"""

# Clamps are written as chained conditionals, not max()/min(): a builtin call per clamp costs
# more than the comparison in this per-tick path.
# ruff: noqa: FURB136

from __future__ import annotations

import math

from ..config import Gains
from ..state import VehicleState
from .types import HoldPoint, Reference

__all__ = [
    "COS_MIN",
    "advance_second_order",
    "attitude_errors",
    "attitude_pseudo_commands",
    "body_rates_of",
    "body_rates_to_euler_rates",
    "body_velocity_of",
    "clip_output",
    "cos_floor",
    "euler_accel_of",
    "euler_accel_to_body",
    "euler_rate_commands",
    "euler_rates_of",
    "euler_rates_to_body",
    "integrator_holds",
    "invert_rates_dynamics",
    "invert_thrust",
    "limit_velocity",
    "outer_loop_tilt",
    "rate_setpoints",
    "second_order_accel",
    "torque_stage",
    "velocity_commands",
    "velocity_pseudo_commands",
    "vertical_thrust",
    "yaw_rate_command",
]

#: |cos| floor [-] for the kinematic divisions (theta = +-90 deg is outside any tilt limit).
COS_MIN = 1e-3
_PI = math.pi
_TWO_PI = 2.0 * math.pi  # geometry.wrap_pi's constants: (a + pi) % (2 pi) - pi


def cos_floor(c: float) -> float:
    """``c`` kept at least ``COS_MIN`` away from zero, sign kept."""
    return c if (c > COS_MIN or c < -COS_MIN) else math.copysign(COS_MIN, c)


def integrator_holds(raw: float, limited: float, push: float) -> bool:
    """Conditional integration: True while a limit clipped ``raw`` to ``limited`` in the
    direction ``push`` (the sign of the output change the integrator asks for) would drive."""
    return raw != limited and ((raw > limited and push > 0.0) or (raw < limited and push < 0.0))


# --------------------------------------------------------------------------- kinematics


def euler_rates_of(
    sphi: float, cphi: float, sth: float, cth_floored: float, p: float, q: float, r: float
) -> tuple[float, float, float]:
    """(phi', theta', psi') [rad/s] from body rates [rad/s]; ``cth_floored`` = cos_floor(cos th)."""
    a = sphi * q + cphi * r
    return p + a * sth / cth_floored, cphi * q - sphi * r, a / cth_floored


def body_velocity_of(
    sphi: float, cphi: float, sth: float, cth: float, spsi: float, cpsi: float,
    vn: float, ve: float, vd: float,
) -> tuple[float, float, float]:
    """Body velocity (u, v, w) = R^T (vn, ve, vd) [m/s] on the sines and cosines of (phi,
    theta, psi) the tick has computed: :func:`antx_offboard.geometry.ned_to_body` term for
    term (the same products in the same order, so the same bits), without its six trig calls."""
    sr_sp, cr_sp = sphi * sth, cphi * sth
    return (
        cth * cpsi * vn + cth * spsi * ve + -sth * vd,
        (sr_sp * cpsi - cphi * spsi) * vn + (sr_sp * spsi + cphi * cpsi) * ve + sphi * cth * vd,
        (cr_sp * cpsi + sphi * spsi) * vn + (cr_sp * spsi - sphi * cpsi) * ve + cphi * cth * vd,
    )


def body_rates_of(
    sphi: float, cphi: float, sth: float, cth: float, phi_dot: float, theta_dot: float,
    psi_dot: float,
) -> tuple[float, float, float]:
    """Body rates (p, q, r) [rad/s] of Euler rates (phi', theta', psi') [rad/s]."""
    return (
        phi_dot - sth * psi_dot,
        cphi * theta_dot + sphi * cth * psi_dot,
        -sphi * theta_dot + cphi * cth * psi_dot,
    )


def euler_accel_of(
    sphi: float, cphi: float, sth: float, cth: float, phi_dot: float, theta_dot: float,
    psi_dot: float, phi_ddot: float, theta_ddot: float, r_dot: float,
) -> tuple[float, float, float]:
    """Body angular accelerations (p', q', r') [rad/s^2] that give Euler accelerations
    (phi'', theta'') with body yaw acceleration ``r_dot``, at the Euler rates given.

    Time derivative of the rate relation (module docstring), yaw row solved for psi''.
    """
    c = cphi * cth
    psi_ddot = (
        r_dot
        + cphi * phi_dot * theta_dot
        + sphi * theta_ddot
        + sphi * cth * phi_dot * psi_dot
        + cphi * sth * theta_dot * psi_dot
    ) / (c if (c > COS_MIN or c < -COS_MIN) else math.copysign(COS_MIN, c))  # cos_floor(c)
    p_dot = phi_ddot - cth * theta_dot * psi_dot - sth * psi_ddot
    q_dot = (
        -sphi * phi_dot * theta_dot
        + cphi * theta_ddot
        + cphi * cth * phi_dot * psi_dot
        - sphi * sth * theta_dot * psi_dot
        + sphi * cth * psi_ddot
    )
    return p_dot, q_dot, r_dot


def body_rates_to_euler_rates(
    phi: float, theta: float, p: float, q: float, r: float
) -> tuple[float, float, float]:
    """(phi', theta', psi') [rad/s] from body rates [rad/s] at (phi, theta) [rad]."""
    return euler_rates_of(
        math.sin(phi), math.cos(phi), math.sin(theta), cos_floor(math.cos(theta)), p, q, r
    )


def euler_rates_to_body(
    phi: float, theta: float, phi_dot: float, theta_dot: float, psi_dot: float
) -> tuple[float, float, float]:
    """Body rates (p, q, r) [rad/s] of Euler rates (phi', theta', psi') at (phi, theta)."""
    return body_rates_of(
        math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta), phi_dot, theta_dot, psi_dot
    )


def euler_accel_to_body(
    phi: float, theta: float, phi_dot: float, theta_dot: float, psi_dot: float,
    phi_ddot: float, theta_ddot: float, r_dot: float,
) -> tuple[float, float, float]:
    """:func:`euler_accel_of` at Euler angles (phi, theta) [rad]."""
    return euler_accel_of(
        math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta),
        phi_dot, theta_dot, psi_dot, phi_ddot, theta_ddot, r_dot,
    )


def invert_rates_dynamics(
    c: tuple[float, ...], nu_p: float, nu_q: float, nu_r: float,
    u: float, v: float, p: float, q: float, r: float,
) -> tuple[float, float, float]:
    """Normalized torques (d_roll, d_pitch, d_yaw) = (CB)^-1 (nu - CA x) for y = (p, q, r).

    Thesis models (Tables 1-3): p' = L_v v + L_p p + L_d d_roll, q' = M_u u + M_q q + M_d d_pitch,
    r' = N_r r + N_d d_yaw. ``c`` = (L_v, L_p, L_d, M_u, M_q, M_d, N_r, N_d).
    """
    Lv, Lp, Ld, Mu, Mq, Md, Nr, Nd = c
    return (nu_p - Lv * v - Lp * p) / Ld, (nu_q - Mu * u - Mq * q) / Md, (nu_r - Nr * r) / Nd


def invert_thrust(
    hover_thrust: float, Z_w: float, Z_d: float, nu_w: float, w: float, phi: float, theta: float
) -> float:
    """Absolute normalized thrust for body w' = nu_w [m/s^2] at (phi, theta) [rad].

    Plant (sim, exact gravity projection): w' = Z_w w + Z_d T + g cos(phi) cos(theta); with the
    trim Z_d T_hover = -g: T = T_hover cos(phi) cos(theta) + (nu_w - Z_w w) / Z_d.
    """
    return hover_thrust * math.cos(phi) * math.cos(theta) + (nu_w - Z_w * w) / Z_d


# --------------------------------------------------------------------------- velocity loop


def limit_velocity(
    a: float, b: float, c: float, horizontal_max: float, vertical_max: float
) -> tuple[float, float, float, bool]:
    """Velocity command (a, b horizontal, c vertical) [m/s] limited: the horizontal norm to
    ``horizontal_max`` (direction kept), c to +-``vertical_max``; and whether a limit clipped."""
    saturated = False
    hn2 = a * a + b * b
    if hn2 > horizontal_max * horizontal_max:
        k = horizontal_max / math.sqrt(hn2)
        a *= k
        b *= k
        saturated = True
    if c > vertical_max:
        c, saturated = vertical_max, True
    elif c < -vertical_max:
        c, saturated = -vertical_max, True
    return a, b, c, saturated


def velocity_commands(
    ref: Reference, hold: HoldPoint, vehicle: VehicleState, excite: bool,
    cpsi: float, spsi: float, k_pos: float, horizontal_max: float, vertical_max: float,
) -> tuple[float, float, float, bool]:
    """(u_cmd, v_cmd, w_cmd) [m/s] into the command filters, and whether a limit clipped.

    The experiment's reference plus, outside the excitation, ``k_pos`` [1/s] times the position
    error to ``hold`` (horizontal part rotated into the heading frame of yaw psi, given as
    ``cpsi, spsi``), then :func:`limit_velocity`.
    """
    a, b, c = ref.u_m_s, ref.v_m_s, ref.w_m_s
    if not excite:
        ex, ey = hold.x_m - vehicle.x_m, hold.y_m - vehicle.y_m
        a += k_pos * (cpsi * ex + spsi * ey)
        b += k_pos * (-spsi * ex + cpsi * ey)
        c += k_pos * (hold.z_m - vehicle.z_m)
    return limit_velocity(a, b, c, horizontal_max, vertical_max)


def velocity_pseudo_commands(
    u_f: float, v_f: float, w_f: float, u_ref: float, v_ref: float,
    i_u: float, i_v: float, i_w: float,
    u_cmd: float, v_cmd: float, w_cmd: float, u: float, v: float, w: float,
    gains_u: Gains, gains_v: Gains, gains_w: Gains, tau: float,
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """Eqs. 7-8 on u, v, w: ``(u_f', v_f', w_f', e_u, e_v, e_w, nu_u, nu_v, nu_w)``.

    First-order command filters of time constant ``tau`` [s]: c_f' = (c_cmd - c_f) / tau. Errors
    e_u = u_ref - u, e_v = v_ref - v (against the filtered command through the attitude-filter
    model, ``u_ref, v_ref``; module docstring of ndi.py), e_w = w_f - w [m/s]. Pseudo-commands
    nu = c_f' + kp e + ki int(e) [m/s^2], ``i_*`` the integrals [m].
    """
    u_fd = (u_cmd - u_f) / tau
    v_fd = (v_cmd - v_f) / tau
    w_fd = (w_cmd - w_f) / tau
    e_u, e_v, e_w = u_ref - u, v_ref - v, w_f - w
    nu_u = u_fd + gains_u.kp * e_u + gains_u.ki * i_u
    nu_v = v_fd + gains_v.kp * e_v + gains_v.ki * i_v
    nu_w = w_fd + gains_w.kp * e_w + gains_w.ki * i_w
    return u_fd, v_fd, w_fd, e_u, e_v, e_w, nu_u, nu_v, nu_w


def outer_loop_tilt(
    nu_u: float, nu_v: float, u: float, v: float, p: float, q: float, cth_floored: float,
    X_u: float, X_q: float, Y_v: float, Y_p: float, g: float, tilt_max: float,
) -> tuple[float, float, float, float]:
    """Eq. 6 on the translational model -> ``(roll_cmd, pitch_cmd, roll_raw, pitch_raw)`` [rad].

    u' = X_u u + X_q q - g sin(theta), v' = Y_v v + Y_p p + g sin(phi) cos(theta), so::

        sin(theta_cmd) = -(nu_u - X_u u - X_q q) / g
        sin(phi_cmd)   =  (nu_v - Y_v v - Y_p p) / (g cos(theta))

    (sines clamped to [-1, 1]); each angle limited to +-``tilt_max``, then both scaled so that
    sqrt(phi^2 + theta^2) <= ``tilt_max`` (small-angle total tilt). ``*_raw``: before the limits.
    """
    s_th = -(nu_u - X_u * u - X_q * q) / g
    pitch_raw = math.asin(1.0 if s_th > 1.0 else (-1.0 if s_th < -1.0 else s_th))
    s_ph = (nu_v - Y_v * v - Y_p * p) / (g * cth_floored)
    roll_raw = math.asin(1.0 if s_ph > 1.0 else (-1.0 if s_ph < -1.0 else s_ph))
    t = tilt_max
    pitch = t if pitch_raw > t else (-t if pitch_raw < -t else pitch_raw)
    roll = t if roll_raw > t else (-t if roll_raw < -t else roll_raw)
    n2 = pitch * pitch + roll * roll
    if n2 > tilt_max * tilt_max:
        k = tilt_max / math.sqrt(n2)
        pitch *= k
        roll *= k
    return roll, pitch, roll_raw, pitch_raw


def vertical_thrust(
    nu_w: float, w: float, cphi_cth: float, hover_thrust: float, Z_w: float, Z_d: float,
) -> float:
    """Eq. 6 on the vertical model: normalized thrust for body w' = ``nu_w`` [m/s^2].

    w' = Z_w w + Z_d T + g cos(phi) cos(theta), Z_d T_hover = -g, so
    T = T_hover cos(phi) cos(theta) + (nu_w - Z_w w) / Z_d (``cphi_cth`` = cos(phi) cos(theta)).
    """
    return hover_thrust * cphi_cth + (nu_w - Z_w * w) / Z_d


# --------------------------------------------------------------------------- attitude filters


def second_order_accel(x: float, x_dot: float, cmd: float, wn2: float, c1: float) -> float:
    """Command filter F(s) = wn^2 / (s^2 + 2 zeta wn s + wn^2): x'' = wn^2 (cmd - x) - c1 x',
    ``wn2`` = wn^2 [rad^2/s^2], ``c1`` = 2 zeta wn [rad/s]."""
    return wn2 * (cmd - x) - c1 * x_dot


def advance_second_order(
    x: float, x_dot: float, x_ddot: float, cmd: float, wn2: float, c1: float, dt: float, n: int
) -> tuple[float, float]:
    """(x, x') after ``dt`` [s] of :func:`second_order_accel` toward ``cmd``: constant
    acceleration over ``n`` sub-steps (``x_ddot``: this tick's, used as is when n == 1)."""
    if n == 1:
        return x + dt * x_dot + 0.5 * dt * dt * x_ddot, x_dot + dt * x_ddot
    h = dt / n
    for _ in range(n):
        xdd = wn2 * (cmd - x) - c1 * x_dot
        x += h * x_dot + 0.5 * h * h * xdd
        x_dot += h * xdd
    return x, x_dot


def attitude_errors(
    roll_f: float, roll_f_dot: float, pitch_f: float, pitch_f_dot: float,
    roll: float, pitch: float, roll_dot: float, pitch_dot: float,
) -> tuple[float, float, float, float]:
    """Eq. 8 on phi, theta: ``(e_roll, e_pitch, e_roll_dot, e_pitch_dot)`` = filtered command
    minus measured angle [rad] and Euler rate [rad/s]."""
    return roll_f - roll, pitch_f - pitch, roll_f_dot - roll_dot, pitch_f_dot - pitch_dot


def yaw_rate_command(
    yaw_ref: float, yaw_f: float, yaw_f_dot: float, yaw: float, yaw_dot: float,
    wn2: float, c1: float, k_yaw: float, yaw_rate_max: float,
) -> tuple[float, float, float, float, bool]:
    """Yaw filter and angle P: ``(ref_step, yaw_f'', r_cmd, r_cmd', saturated)``.

    The filter tracks ``yaw_ref`` the short way round (``ref_step`` = wrap(yaw_ref - yaw_f)
    [rad]); r_cmd = psi_f' + k_psi wrap(psi_f - psi) [rad/s], limited to +-``yaw_rate_max``
    (its derivative r_cmd' = psi_f'' + k_psi (psi_f' - psi') [rad/s^2], zero when limited).
    """
    ref_step = (yaw_ref - yaw_f + _PI) % _TWO_PI - _PI  # wrap_pi, written out (as below)
    yaw_f_ddot = wn2 * ref_step - c1 * yaw_f_dot
    r_raw = yaw_f_dot + k_yaw * ((yaw_f - yaw + _PI) % _TWO_PI - _PI)
    if r_raw > yaw_rate_max:
        return ref_step, yaw_f_ddot, yaw_rate_max, 0.0, True
    if r_raw < -yaw_rate_max:
        return ref_step, yaw_f_ddot, -yaw_rate_max, 0.0, True
    return ref_step, yaw_f_ddot, r_raw, yaw_f_ddot + k_yaw * (yaw_f_dot - yaw_dot), False


# --------------------------------------------------------------------------- output stages


def attitude_pseudo_commands(
    roll_f_ddot: float, pitch_f_ddot: float, r_cmd_dot: float,
    e_roll: float, e_pitch: float, e_roll_dot: float, e_pitch_dot: float, e_r: float,
    i_roll: float, i_pitch: float, i_yaw_rate: float,
    gains_roll: Gains, gains_pitch: Gains, gains_yaw_rate: Gains,
) -> tuple[float, float, float]:
    """Eq. 7, relative degree 2 (Table 5 PID) and yaw-rate PI: ``(nu_roll, nu_pitch, nu_yaw)``.

    nu_phi = phi_f'' + kd e' + kp e + ki int(e) [rad/s^2] (theta alike);
    nu_r = r_cmd' + kp e_r + ki int(e_r), e_r = r_cmd - r.
    """
    nu_roll = (
        roll_f_ddot + gains_roll.kd * e_roll_dot + gains_roll.kp * e_roll + gains_roll.ki * i_roll
    )
    nu_pitch = (
        pitch_f_ddot + gains_pitch.kd * e_pitch_dot + gains_pitch.kp * e_pitch
        + gains_pitch.ki * i_pitch
    )
    nu_yaw = r_cmd_dot + gains_yaw_rate.kp * e_r + gains_yaw_rate.ki * i_yaw_rate
    return nu_roll, nu_pitch, nu_yaw


def torque_stage(
    p_dot: float, q_dot: float, r_dot: float, u: float, v: float, p: float, q: float, r: float,
    rotational: tuple[float, ...],
) -> tuple[float, float, float]:
    """Eq. 6 on the rotational model: normalized torques (:func:`invert_rates_dynamics`) for
    the body accelerations (p', q', r') [rad/s^2]; ``rotational`` = (L_v, L_p, L_d, M_u, M_q,
    M_d, N_r, N_d)."""
    Lv, Lp, Ld, Mu, Mq, Md, Nr, Nd = rotational  # invert_rates_dynamics, written out
    return (p_dot - Lv * v - Lp * p) / Ld, (q_dot - Mu * u - Mq * q) / Md, (r_dot - Nr * r) / Nd


def euler_rate_commands(
    roll_f_dot: float, pitch_f_dot: float, e_roll: float, e_pitch: float,
    i_roll: float, i_pitch: float, z_roll: float, z_pitch: float,
    gains_roll: Gains, gains_pitch: Gains,
) -> tuple[float, float, float, float]:
    """The Table 5 PID integrated once (rates stage): ``(phi_cmd', theta_cmd', slope_roll,
    slope_pitch)`` [rad/s, rad/s^2].

    phi_cmd' = phi_f' + kd e + z, z = int(slope) dt, slope = kp e + ki int(e): with an ideal rate
    loop the error polynomial is that of the PID, s^3 + kd s^2 + kp s + ki.
    """
    slope_roll = gains_roll.kp * e_roll + gains_roll.ki * i_roll
    slope_pitch = gains_pitch.kp * e_pitch + gains_pitch.ki * i_pitch
    return (
        roll_f_dot + gains_roll.kd * e_roll + z_roll,
        pitch_f_dot + gains_pitch.kd * e_pitch + z_pitch,
        slope_roll,
        slope_pitch,
    )


def rate_setpoints(
    sphi: float, cphi: float, sth: float, cth: float,
    roll_rate_cmd: float, pitch_rate_cmd: float, yaw_rate_cmd: float,
    inversion: bool, p: float, q: float, p_dot: float, q_dot: float, r_cmd_dot: float,
    alpha: tuple[float, float, float], tau: tuple[float, float, float],
) -> tuple[float, float, float]:
    """Body-rate setpoints (p_sp, q_sp, r_sp) [rad/s] of the rates stage.

    The Euler-rate commands (phi', theta' from :func:`euler_rate_commands`, the yaw-angle P's
    r_cmd as psi') mapped to body rates by the exact inverse kinematics (rates stage ``ideal``).
    ``inversion``: eq. 6 on PX4's rate loop p' = (p_sp - p) / tau: p_sp = p_hat + tau p', with
    p_hat = (1 - alpha) p_cmd + alpha p (rates_design) and (p', q') the body-acceleration
    pseudo-commands; yaw r_sp = r_cmd + tau_yaw r_cmd' (``alpha``, ``tau`` per roll, pitch, yaw).
    """
    # body_rates_of, written out
    pc = roll_rate_cmd - sth * yaw_rate_cmd
    qc = cphi * pitch_rate_cmd + sphi * cth * yaw_rate_cmd
    rc = -sphi * pitch_rate_cmd + cphi * cth * yaw_rate_cmd
    if inversion:
        a1, a2, _ = alpha
        t1, t2, t3 = tau
        pc = pc + a1 * (p - pc) + t1 * p_dot
        qc = qc + a2 * (q - qc) + t2 * q_dot
        rc = rc + t3 * cphi * cth * r_cmd_dot
    return pc, qc, rc


def clip_output(raw: float, limit: float, push: float) -> tuple[float, bool, bool]:
    """``raw`` clipped to +-``limit``: ``(value, saturated, integrator_holds)``; see
    :func:`integrator_holds` for ``push``."""
    if raw > limit:
        return limit, True, push > 0.0
    if raw < -limit:
        return -limit, True, push < 0.0
    return raw, False, False
