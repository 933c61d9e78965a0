"""The NDI law's stage functions (antx_offboard/control/stages.py), one behaviour each.

Every expected number is computed here by hand from the thesis equations (section 4, eqs. 5-8)
with the Table 5 gains of the seed text (roll/pitch PID 136/200/20, u/v/w PI 1.8/1, yaw-rate
PI 45/625), round model coefficients, or the closed-form response of the command filter.
The last test checks that Controller.step is made of these functions.
"""

import math

import pytest

from antx_offboard.config import ControllerConfig, Gains
from antx_offboard.control import (
    Controller,
    ControllerState,
    HoldPoint,
    Injection,
    Reference,
    ndi,
    stages,
)
from antx_offboard.control.stages import (
    advance_second_order,
    attitude_errors,
    attitude_pseudo_commands,
    body_rates_of,
    body_velocity_of,
    clip_output,
    cos_floor,
    euler_accel_of,
    euler_rate_commands,
    euler_rates_of,
    integrator_holds,
    limit_velocity,
    outer_loop_tilt,
    rate_setpoints,
    second_order_accel,
    torque_stage,
    velocity_commands,
    velocity_pseudo_commands,
    vertical_thrust,
    yaw_rate_command,
)
from antx_offboard.files import load_model
from antx_offboard.paths import default_model_path
from antx_offboard.state import VehicleState

# Table 5 (seed text, "Tuned controller parameters")
ATTITUDE = Gains(136.0, 200.0, 20.0)
VELOCITY = Gains(1.8, 1.0, 0.0)
YAW_RATE = Gains(45.0, 625.0, 0.0)
G = 9.81
approx = pytest.approx


# --------------------------------------------------------------------------- zero case


def test_zero_case_every_stage_gives_zero_or_the_trim():
    assert velocity_commands(Reference(), HoldPoint(), VehicleState(), False, 1.0, 0.0, 1.0, 5.0,
                             2.0) == (0.0, 0.0, 0.0, False)
    assert velocity_pseudo_commands(*[0.0] * 14, VELOCITY, VELOCITY, VELOCITY, 0.35) == (0.0,) * 9
    assert outer_loop_tilt(*[0.0] * 6, 1.0, -0.1, 0.2, -0.1, -0.2, G, 0.35) == (0.0,) * 4
    assert vertical_thrust(0.0, 0.0, 1.0, 0.41, -0.5, -23.748) == 0.41
    assert yaw_rate_command(0.0, 0.0, 0.0, 0.0, 0.0, 16.0, 8.0, 2.5, 1.0) == (0.0,) * 4 + (False,)
    assert attitude_pseudo_commands(*[0.0] * 11, ATTITUDE, ATTITUDE, YAW_RATE) == (0.0,) * 3
    assert euler_accel_of(0.0, 1.0, 0.0, 1.0, *[0.0] * 6) == (0.0,) * 3


# --------------------------------------------------------------------------- velocity loop


def test_velocity_commands_add_the_position_error_rotated_into_the_heading_frame():
    # GIVEN heading east (cos psi 0, sin psi 1), the vehicle 1 m north of and 0.5 m below the hold
    vehicle = VehicleState(x_m=1.0, y_m=0.0, z_m=-9.5)
    hold = HoldPoint(0.0, 0.0, -10.0, math.pi / 2)
    ref = Reference(0.1, 0.2, 0.0)
    # WHEN the position hold is on (k_pos 1 /s)
    got = velocity_commands(ref, hold, vehicle, False, 0.0, 1.0, 1.0, 5.0, 2.0)
    # THEN back south is to the right when heading east: v += 1 m/s; up 0.5 m is w = -0.5 m/s
    assert got == (0.1, 0.2 + 1.0, -0.5, False)
    # and during the excitation only the reference counts
    assert velocity_commands(ref, hold, vehicle, True, 0.0, 1.0, 1.0, 5.0, 2.0) == (
        0.1, 0.2, 0.0, False)


def test_limit_velocity_scales_the_horizontal_norm_and_clips_the_vertical():
    a, b, c, sat = limit_velocity(3.0, 4.0, 2.0, 2.5, 1.0)
    assert (a, b, c, sat) == (approx(1.5), approx(2.0), 1.0, True)
    assert limit_velocity(0.3, 0.4, -3.0, 2.5, 1.0) == (0.3, 0.4, -1.0, True)
    assert limit_velocity(0.3, 0.4, -0.2, 2.5, 1.0) == (0.3, 0.4, -0.2, False)


def test_velocity_pseudo_commands_are_filter_rate_plus_table5_pi():
    # u: filter 0.2 -> cmd 0.55 with tau 0.35: u_f' = 1.0; e = u_ref - u = 0.3 - 0.1; int e 0.05
    # v: at rest on its command, only the integral acts; w: e = w_f - w (no attitude-filter ref)
    got = velocity_pseudo_commands(
        0.2, 0.0, 0.1, 0.3, 0.0, 0.05, -0.02, 0.01,
        0.55, 0.0, -0.075, 0.1, 0.0, 0.3,
        VELOCITY, VELOCITY, VELOCITY, 0.35,
    )
    u_fd, v_fd, w_fd, e_u, e_v, e_w, nu_u, nu_v, nu_w = got
    assert (u_fd, v_fd, w_fd) == (approx(1.0), 0.0, approx(-0.5))
    assert (e_u, e_v, e_w) == (approx(0.2), 0.0, approx(-0.2))
    assert nu_u == approx(1.0 + 1.8 * 0.2 + 1.0 * 0.05)
    assert nu_v == approx(-0.02)
    assert nu_w == approx(-0.5 + 1.8 * -0.2 + 0.01)


def test_outer_loop_tilt_inverts_the_translational_model():
    # u' = X_u u + X_q q - g sin(theta): for u' = nu_u = -0.3 at u = 1, q = 0.5 with X_u -0.1,
    # X_q 0.2: g sin(theta) = X_u u + X_q q - nu_u = -0.1 + 0.1 + 0.3 = 0.3
    # v' = Y_v v + Y_p p + g sin(phi) cos(theta) at theta with cos 0.8: sin(phi) = (0.2 + 0.1) / (g 0.8)
    roll, pitch, roll_raw, pitch_raw = outer_loop_tilt(
        -0.3, 0.2, 1.0, 0.5, 0.25, 0.5, 0.8, -0.1, 0.2, -0.2, 0.4, G, 1.0
    )
    assert pitch == pitch_raw == approx(math.asin(0.3 / G))
    # Y_v v + Y_p p = -0.1 + 0.1 = 0
    assert roll == roll_raw == approx(math.asin(0.2 / (G * 0.8)))


def test_outer_loop_tilt_limits_each_angle_then_the_total_tilt():
    s = math.sin(0.3)
    # both raw 0.3 rad, each within 0.35, norm 0.424 > 0.35: both scaled by 0.35 / 0.424
    roll, pitch, roll_raw, pitch_raw = outer_loop_tilt(
        -G * s, G * s, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, G, 0.35
    )
    assert (roll_raw, pitch_raw) == (approx(0.3), approx(0.3))
    assert (roll, pitch) == (approx(0.35 / math.sqrt(2)), approx(0.35 / math.sqrt(2)))
    # an impossible demand (|sin| > 1) is pi/2 raw, the tilt limit after
    roll, pitch, roll_raw, pitch_raw = outer_loop_tilt(
        -2 * G, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, G, 0.35
    )
    assert (pitch_raw, pitch, roll) == (approx(math.pi / 2), 0.35, 0.0)


def test_vertical_thrust_is_the_hover_trim_projected_plus_the_inversion():
    # Table 4: Z_d -23.748, T_hover = g / |Z_d|; Z_w -0.5; nu_w -1 at w 0.2, cos phi cos theta 0.9
    h = 9.80665 / 23.748
    assert vertical_thrust(0.0, 0.0, 1.0, h, -0.5, -23.748) == h
    t = vertical_thrust(-1.0, 0.2, 0.9, h, -0.5, -23.748)
    assert t == approx(h * 0.9 + (-1.0 + 0.5 * 0.2) / -23.748)


# --------------------------------------------------------------------------- attitude filters


def test_second_order_filter_acceleration_and_one_step():
    # wn 12, zeta 1 (configs/default.yaml): x'' = 144 (cmd - x) - 24 x'
    assert second_order_accel(0.0, 0.0, 1.0, 144.0, 24.0) == 144.0
    assert second_order_accel(0.5, 2.0, 1.0, 144.0, 24.0) == 144.0 * 0.5 - 24.0 * 2.0
    x, xd = advance_second_order(0.0, 0.0, 144.0, 1.0, 144.0, 24.0, 0.004, 1)
    assert (x, xd) == (approx(0.5 * 0.004**2 * 144.0), approx(0.004 * 144.0))


def test_second_order_filter_substeps_follow_the_exact_step_response():
    # critically damped: x(t) = 1 - (1 + wn t) exp(-wn t), x'(t) = wn^2 t exp(-wn t)
    wn, t = 12.0, 0.05
    # (constant acceleration per sub-step: first order in the sub-step, error ~ 5e-5 here)
    x, xd = advance_second_order(0.0, 0.0, 144.0, 1.0, wn * wn, 2 * wn, t, 1000)
    assert x == approx(1 - (1 + wn * t) * math.exp(-wn * t), abs=1e-4)
    assert xd == approx(wn * wn * t * math.exp(-wn * t), abs=2e-3)
    # two sub-steps by hand (h = 0.015): a1 = 144, then a2 = 144 (1 - 0.0162) - 24 * 2.16
    x, xd = advance_second_order(0.0, 0.0, 144.0, 1.0, 144.0, 24.0, 0.03, 2)
    a2 = 144.0 * (1 - 0.0162) - 24.0 * 2.16
    assert x == approx(0.0162 + 0.015 * 2.16 + 0.5 * 0.015**2 * a2)
    assert xd == approx(2.16 + 0.015 * a2)


def test_attitude_errors_are_filtered_command_minus_measurement():
    assert attitude_errors(0.1, 0.5, -0.2, 0.0, 0.05, -0.1, 0.2, 0.3) == approx(
        (0.05, -0.1, 0.3, -0.3)
    )


def test_yaw_filter_goes_the_short_way_round_and_the_p_gives_the_rate_command():
    # reference 3.0 rad, filter at -3.0 rad: the short way is -(2 pi - 6) rad
    step, yaw_f_dd, r_cmd, r_cmd_dot, sat = yaw_rate_command(
        3.0, -3.0, 0.1, 3.1, 0.05, 16.0, 8.0, 2.5, 5.0
    )
    assert step == approx(6.0 - 2 * math.pi)
    assert yaw_f_dd == approx(16.0 * (6.0 - 2 * math.pi) - 8.0 * 0.1)
    # filter -3.0 vs yaw 3.1: wrap(-6.1) = 2 pi - 6.1
    assert r_cmd == approx(0.1 + 2.5 * (2 * math.pi - 6.1))
    assert r_cmd_dot == approx(yaw_f_dd + 2.5 * (0.1 - 0.05))
    assert not sat


def test_yaw_rate_command_saturates_with_zero_feedforward():
    *_, r_cmd, r_cmd_dot, sat = yaw_rate_command(0.0, 1.0, 0.0, 0.0, 0.0, 16.0, 8.0, 2.5, 1.0)
    assert (r_cmd, r_cmd_dot, sat) == (1.0, 0.0, True)
    *_, r_cmd, r_cmd_dot, sat = yaw_rate_command(0.0, -1.0, 0.0, 0.0, 0.0, 16.0, 8.0, 2.5, 1.0)
    assert (r_cmd, r_cmd_dot, sat) == (-1.0, 0.0, True)


# --------------------------------------------------------------------------- output stages


def test_attitude_pseudo_commands_are_the_table5_pid_and_yaw_rate_pi():
    nu = attitude_pseudo_commands(
        2.0, -1.0, 0.3, 0.01, -0.02, 0.1, 0.05, 0.02, 0.001, -0.002, 0.003,
        ATTITUDE, ATTITUDE, YAW_RATE,
    )
    assert nu == approx((
        2.0 + 20 * 0.1 + 136 * 0.01 + 200 * 0.001,
        -1.0 + 20 * 0.05 + 136 * -0.02 + 200 * -0.002,
        0.3 + 45 * 0.02 + 625 * 0.003,
    ))


def test_euler_accelerations_at_level_attitude():
    # phi = theta = 0: p = phi' - psi' * 0, q = theta' , r = psi'; differentiating the full
    # relation there: p' = phi'' - theta' psi', q' = theta'' + phi' psi', r' given
    p_dot, q_dot, r_dot = euler_accel_of(0.0, 1.0, 0.0, 1.0, 0.2, 0.1, 0.3, 1.5, -0.5, 0.4)
    assert (p_dot, q_dot, r_dot) == (approx(1.5 - 0.1 * 0.3), approx(-0.5 + 0.2 * 0.3), 0.4)


def test_euler_rates_and_body_rates_at_a_tilt():
    # phi = 30 deg, theta = 0: p = phi', q = cos(phi) theta' + sin(phi) psi', r = -sin(phi) theta'
    # + cos(phi) psi'
    s, c = 0.5, math.sqrt(3) / 2
    assert body_rates_of(s, c, 0.0, 1.0, 0.1, 0.2, 0.3) == approx(
        (0.1, c * 0.2 + s * 0.3, -s * 0.2 + c * 0.3)
    )
    assert euler_rates_of(s, c, 0.0, 1.0, *body_rates_of(s, c, 0.0, 1.0, 0.1, 0.2, 0.3)) == approx(
        (0.1, 0.2, 0.3)
    )
    assert cos_floor(0.0) == 1e-3 and cos_floor(-1e-5) == -1e-3 and cos_floor(0.5) == 0.5


def test_body_velocity_is_the_ned_velocity_rotated_into_the_body_frame():
    # heading 90 deg (east), level: north is the body's left (-v), east its front (+u)
    assert body_velocity_of(0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0, 2.0, 0.5) == approx((2.0, -1.0, 0.5))
    # pitch 30 deg nose up, heading north: a NED (1, 0, 0) is u = cos 30, w = sin 30 (body z down
    # tilts forward); NED down (0, 0, 1) is u = -sin 30, w = cos 30
    s, c = 0.5, math.sqrt(3) / 2
    assert body_velocity_of(0.0, 1.0, s, c, 0.0, 1.0, 1.0, 0.0, 0.0) == approx((c, 0.0, s))
    assert body_velocity_of(0.0, 1.0, s, c, 0.0, 1.0, 0.0, 0.0, 1.0) == approx((-s, 0.0, c))
    # a general attitude: R^T of scipy's ZYX rotation, and the same bits as geometry.ned_to_body
    from scipy.spatial.transform import Rotation

    from antx_offboard.geometry import ned_to_body

    phi, th, psi, vel = 0.3, -0.2, 2.5, (1.2, -0.7, 0.4)
    trig = (math.sin(phi), math.cos(phi), math.sin(th), math.cos(th), math.sin(psi), math.cos(psi))
    expected = Rotation.from_euler("ZYX", [psi, th, phi]).as_matrix().T @ vel
    assert body_velocity_of(*trig, *vel) == approx(tuple(expected), abs=1e-12)
    assert body_velocity_of(*trig, *vel) == ned_to_body(phi, th, psi, *vel)


def test_torque_stage_inverts_the_rotational_model():
    # p' = L_v v + L_p p + L_d d: d = (p' - L_v v - L_p p) / L_d, the same for q (M_u u, M_q q)
    # and r (N_r r)
    c = (0.5, -2.0, 40.0, -0.4, -1.5, 35.0, -0.8, 5.0)
    d = torque_stage(10.0, -5.0, 1.0, 0.2, -0.1, 0.3, -0.2, 0.1, c)
    assert d == approx((
        (10.0 - 0.5 * -0.1 + 2.0 * 0.3) / 40.0,
        (-5.0 + 0.4 * 0.2 + 1.5 * -0.2) / 35.0,
        (1.0 + 0.8 * 0.1) / 5.0,
    ))


def test_euler_rate_commands_are_the_pid_integrated_once():
    rate_roll, rate_pitch, slope_roll, slope_pitch = euler_rate_commands(
        0.1, -0.05, 0.02, -0.01, 0.001, 0.003, 0.01, -0.02, ATTITUDE, ATTITUDE
    )
    assert (rate_roll, rate_pitch) == (approx(0.1 + 20 * 0.02 + 0.01),
                                       approx(-0.05 + 20 * -0.01 - 0.02))
    assert (slope_roll, slope_pitch) == (approx(136 * 0.02 + 200 * 0.001),
                                         approx(136 * -0.01 + 200 * 0.003))


def test_rate_setpoints_ideal_and_inversion():
    # level: the Euler-rate commands are the body-rate setpoints
    assert rate_setpoints(0.0, 1.0, 0.0, 1.0, 0.1, 0.2, 0.3, False, 9.0, 9.0, 9.0, 9.0, 9.0,
                          (1.0, 1.0, 1.0), (1.0, 1.0, 1.0)) == (0.1, 0.2, 0.3)
    # inversion, roll alpha 0 (model prediction), pitch alpha 1 (measured rate):
    # p_sp = p_cmd + tau p', q_sp = q + tau q', r_sp = r_cmd + tau_yaw cos(phi)cos(theta) r_cmd'
    got = rate_setpoints(0.0, 1.0, 0.0, 1.0, 0.1, 0.2, 0.3, True, -0.4, 0.05, 2.0, -3.0, 1.5,
                         (0.0, 1.0, 0.0), (0.05, 0.1, 0.2))
    assert got == approx((0.1 + 0.05 * 2.0, 0.05 + 0.1 * -3.0, 0.3 + 0.2 * 1.5))


def test_clip_output_and_conditional_integration():
    assert clip_output(0.5, 1.0, 1.0) == (0.5, False, False)
    assert clip_output(1.5, 1.0, 1.0) == (1.0, True, True)  # pushing further into the limit
    assert clip_output(1.5, 1.0, -1.0) == (1.0, True, False)  # pulling back out: integrate
    assert clip_output(-1.5, 1.0, -1.0) == (-1.0, True, True)
    assert integrator_holds(1.5, 1.0, 0.1) and not integrator_holds(1.5, 1.0, -0.1)
    assert integrator_holds(-1.5, -1.0, -0.1) and not integrator_holds(1.0, 1.0, 0.1)


# --------------------------------------------------------------------------- the law is these


def test_controller_step_is_made_of_the_stage_functions(monkeypatch):
    called = set()

    def spy(name):
        fn = getattr(stages, name)

        def wrapped(*a):
            called.add(name)
            return fn(*a)

        return wrapped

    names = [n for n in ndi.__dict__ if n in stages.__all__ and callable(getattr(stages, n))]
    for n in names:
        monkeypatch.setattr(ndi, n, spy(n))
    model = load_model(default_model_path())
    vs = VehicleState(z_m=-10.0, p_rad_s=0.1, vx_m_s=0.2)
    for stage, rstage in (("torque", "ideal"), ("rates", "inversion"), ("rates", "ideal")):
        c = Controller(ControllerConfig(), model, model.hover_thrust, output=stage,
                       rates_stage=rstage)
        _, out = c.step(ControllerState(), vs, Reference(0.1), Injection(), 0.004, HoldPoint())
        assert out.finite
    expected = {
        "velocity_commands", "velocity_pseudo_commands", "outer_loop_tilt", "vertical_thrust",
        "second_order_accel", "advance_second_order", "attitude_errors", "yaw_rate_command",
        "attitude_pseudo_commands", "euler_accel_of", "torque_stage", "euler_rate_commands",
        "rate_setpoints", "clip_output", "integrator_holds", "euler_rates_of", "body_velocity_of",
    }
    assert expected <= called
