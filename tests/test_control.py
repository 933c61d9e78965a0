"""NDI controller, unit behaviour (PX4 RateControl test style: zero case first, one behaviour each).

Numbers are computed here independently: by hand from the thesis equations (section 4, eqs. 5-8,
Table 5), with numpy on the thesis matrices, or by finite differences.
"""

import ast
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from antx_offboard.config import ControllerConfig, ControllerLimits
from antx_offboard.control import (
    DT_MAX_S,
    DT_MIN_S,
    Controller,
    ControllerState,
    HoldPoint,
    Injection,
    RatesCommand,
    Reference,
    TorqueCommand,
    body_rates_to_euler_rates,
    euler_accel_to_body,
    euler_rates_to_body,
    invert_rates_dynamics,
)
from antx_offboard.model import complete, load_model
from antx_offboard.paths import default_model_path
from antx_offboard.state import VehicleState

G = 9.80665
DT = 0.004
HOVER = 9.80665 / 23.748  # g / |Z_d|, Table 4
STAGES = ("torque", "rates")


@pytest.fixture(scope="module")
def model():
    return load_model(default_model_path())


def ctl(model, stage, cfg=None):
    # the pinned rates-stage numbers here are the ideal-rate-loop stage (rates_stage: ideal);
    # the inversion has its own tests (tests/test_rates_inversion.py)
    return Controller(
        cfg or ControllerConfig(), model, model.hover_thrust, output=stage, rates_stage="ideal"
    )


def hover_state(**kw):
    return VehicleState(**{"t_s": 0.0, "z_m": -10.0, **kw})


HOLD = HoldPoint(0.0, 0.0, -10.0, 0.0)


def W(phi, theta):
    """Body rates = W(phi, theta) @ Euler rates (ZYX), written out here for the tests."""
    return np.array(
        [
            [1.0, 0.0, -math.sin(theta)],
            [0.0, math.cos(phi), math.sin(phi) * math.cos(theta)],
            [0.0, -math.sin(phi), math.cos(phi) * math.cos(theta)],
        ]
    )


# --------------------------------------------------------------------------- zero case


@pytest.mark.parametrize("stage", STAGES)
def test_zero_case_trim_hover_gives_zero_and_hover_thrust_exactly(model, stage):
    # GIVEN trimmed hover at the hold point, zero reference and injection
    c = ctl(model, stage)
    vs = hover_state()
    st = c.initial_state(vs, HOLD)
    for _ in range(100):
        st, out = c.step(st, vs, Reference(), Injection(), DT, HOLD)
        # THEN exactly zero rates/torques and the hover thrust g/|Z_d|, every tick
        assert out.finite and out.fault == ""
        cmd = out.command
        if stage == "torque":
            assert isinstance(cmd, TorqueCommand)
            assert (cmd.roll, cmd.pitch, cmd.yaw) == (0.0, 0.0, 0.0)
        else:
            assert isinstance(cmd, RatesCommand)
            assert (cmd.roll_rate_rad_s, cmd.pitch_rate_rad_s, cmd.yaw_rate_rad_s) == (
                0.0,
                0.0,
                0.0,
            )
        assert cmd.thrust == HOVER
    assert st.ticks == 100 and st.i_u == st.i_w == st.i_roll == st.z_roll == 0.0


# --------------------------------------------------------------------------- inversion


def test_rates_dynamics_inversion_equals_cb_inverse_on_thesis_matrices(model):
    # y = (p, q, r, w) of the complete model (states u q theta v p phi r psi w,
    # inputs delta_long, delta_lat, delta_dir, delta_vert): delta = (CB)^-1 (nu - C A x)
    ss = complete(model)
    idx = [ss.states.index(k) for k in ("p", "q", "r", "w")]
    C = np.eye(9)[idx]
    x = np.array([0.3, -0.2, 0.05, -0.4, 0.15, -0.03, 0.25, 0.0, 0.1])  # u q th v p phi r psi w
    nu = np.array([2.0, -3.0, 1.5, 0.4])
    delta = np.linalg.solve(C @ ss.B, nu - C @ ss.A @ x)  # long, lat, dir, vert
    c = tuple(model.value(k) for k in ("L_v", "L_p", "L_d", "M_u", "M_q", "M_d", "N_r", "N_d"))
    d_roll, d_pitch, d_yaw = invert_rates_dynamics(
        c, nu[0], nu[1], nu[2], u=x[0], v=x[3], p=x[4], q=x[1], r=x[6]
    )
    assert_allclose([d_pitch, d_roll, d_yaw], delta[:3], rtol=1e-12)


@pytest.mark.parametrize("stage", STAGES)
def test_step_applies_table5_law_and_inversion(model, stage):
    # GIVEN level attitude, body rates, a moving vehicle with its velocity exactly matched by
    # the filters (zero velocity errors), and hand-set filter/integrator states
    p, q, r = 0.1, -0.05, 0.02
    u, v, w = 0.2, -0.1, 0.05
    vs = hover_state(p_rad_s=p, q_rad_s=q, r_rad_s=r, vx_m_s=u, vy_m_s=v, vz_m_s=w)
    st = ControllerState(
        u_f_m_s=u,
        v_f_m_s=v,
        w_f_m_s=0.1,
        u_ref_m_s=u,
        v_ref_m_s=v,
        i_u=0.004,
        i_v=-0.003,
        i_w=0.05,
        roll_f_rad=0.02,
        roll_f_dot_rad_s=0.1,
        pitch_f_rad=-0.01,
        pitch_f_dot_rad_s=0.03,
        yaw_f_rad=0.05,
        yaw_f_dot_rad_s=0.1,
        i_roll=0.001,
        i_pitch=-0.002,
        i_yaw_rate=0.003,
        z_roll=0.01,
        z_pitch=-0.02,
    )
    ref = Reference(u_m_s=u, v_m_s=v, w_m_s=0.0)  # hold point = position: commands = ref
    c = ctl(model, stage)
    _, out = c.step(st, vs, ref, Injection(), DT, HOLD)
    s = out.status
    X = model.values()
    tau, wn, zeta, wy, zy, k_yaw = 0.35, 12.0, 1.0, 4.0, 1.0, 2.5
    # outer loop: u_f' = (u_c - u_f)/tau = 0, e = 0, nu = ki * int e; inversion with exact gravity
    nu_u, nu_v = 1.0 * 0.004, 1.0 * -0.003
    theta_c = math.asin(-(nu_u - X["X_u"] * u - X["X_q"] * q) / G)
    phi_c = math.asin((nu_v - X["Y_v"] * v - X["Y_p"] * p) / G)
    assert s.pitch_cmd_rad == pytest.approx(theta_c, rel=1e-12)
    assert s.roll_cmd_rad == pytest.approx(phi_c, rel=1e-12)
    # vertical: w_f' = (0 - 0.1)/tau, PI 1.8/1, T = T_hover + (nu_w - Z_w w)/Z_d at level
    nu_w = (0.0 - 0.1) / tau + 1.8 * (0.1 - w) + 1.0 * 0.05
    assert out.command.thrust == pytest.approx(HOVER + (nu_w - X["Z_w"] * w) / X["Z_d"], rel=1e-12)
    # attitude filters: x'' = wn^2 (cmd - x) - 2 zeta wn x'
    phi_fdd = wn**2 * (phi_c - 0.02) - 2 * zeta * wn * 0.1
    th_fdd = wn**2 * (theta_c + 0.01) - 2 * zeta * wn * 0.03
    # yaw: filter on trim yaw 0, P 2.5 -> r_cmd; at level psi' = r
    psi_fdd = wy**2 * (0.0 - 0.05) - 2 * zy * wy * 0.1
    r_cmd = 0.1 + k_yaw * 0.05
    r_cmd_dot = psi_fdd + k_yaw * (0.1 - r)
    assert s.yaw_rate_cmd_rad_s == pytest.approx(r_cmd, rel=1e-12)
    if stage == "torque":
        # Table 5 PID 136/200/20 and yaw-rate PI 45/625
        nu_roll = phi_fdd + 20 * (0.1 - p) + 136 * 0.02 + 200 * 0.001
        nu_pitch = th_fdd + 20 * (0.03 - q) + 136 * -0.01 + 200 * -0.002
        nu_yaw = r_cmd_dot + 45 * (r_cmd - r) + 625 * 0.003
        assert (s.nu_roll, s.nu_pitch, s.nu_yaw) == pytest.approx(
            (nu_roll, nu_pitch, nu_yaw), rel=1e-12
        )
        ssm = complete(model)
        idx = [ssm.states.index(k) for k in ("q", "p", "r")]
        C = np.eye(9)[idx]
        x = np.zeros(9)
        for k, val in (("u", u), ("v", v), ("w", w), ("p", p), ("q", q), ("r", r)):
            x[ssm.states.index(k)] = val
        # Euler -> body accelerations at phi = theta = 0 (derivative of p = phi' - sin(theta) psi',
        # q = cos(phi) theta' + sin(phi) cos(theta) psi' with theta' = q, psi' = r there)
        q_dot, p_dot = nu_pitch + p * r, nu_roll - q * r
        delta = np.linalg.solve(
            (C @ ssm.B)[:, :3], np.array([q_dot, p_dot, nu_yaw]) - C @ ssm.A @ x
        )
        cmd = out.command
        assert_allclose([cmd.pitch, cmd.roll, cmd.yaw], delta, rtol=1e-12)
    else:
        # the same PID integrated once: phi_dot_cmd = phi_f' + kd e + z; level: p = phi', r = r_cmd
        cmd = out.command
        assert cmd.roll_rate_rad_s == pytest.approx(0.1 + 20 * 0.02 + 0.01, rel=1e-12)
        assert cmd.pitch_rate_rad_s == pytest.approx(0.03 + 20 * -0.01 - 0.02, rel=1e-12)
        assert cmd.yaw_rate_rad_s == pytest.approx(r_cmd, rel=1e-12)


# --------------------------------------------------------------------------- kinematics


def test_body_rates_to_euler_rates_inverts_W():
    phi, th = 0.3, -0.4
    omega = np.array([0.2, -0.5, 0.7])
    expected = np.linalg.solve(W(phi, th), omega)
    assert_allclose(body_rates_to_euler_rates(phi, th, *omega), expected, rtol=1e-12)


def test_euler_rates_to_body_is_W():
    phi, th, eta_d = -0.25, 0.35, np.array([0.4, -0.3, 0.6])
    assert_allclose(euler_rates_to_body(phi, th, *eta_d), W(phi, th) @ eta_d, rtol=1e-12)


def test_euler_accel_to_body_matches_finite_difference():
    # eta(t) = eta0 + eta_d t + eta_dd t^2 / 2 ; omega(t) = W(eta(t)) eta'(t); d omega/dt at t=0
    eta0, eta_d, eta_dd = (
        np.array([0.3, -0.2, 1.0]),
        np.array([0.5, -0.4, 0.8]),
        np.array([2.0, -1.5, 0.7]),
    )

    def omega(t):
        eta = eta0 + eta_d * t + 0.5 * eta_dd * t * t
        return W(eta[0], eta[1]) @ (eta_d + eta_dd * t)

    h = 1e-6
    om_dot = (omega(h) - omega(-h)) / (2 * h)
    got = euler_accel_to_body(
        eta0[0], eta0[1], eta_d[0], eta_d[1], eta_d[2], eta_dd[0], eta_dd[1], om_dot[2]
    )
    assert_allclose(got, om_dot, rtol=1e-7, atol=1e-8)


# --------------------------------------------------------------------------- hold, yaw


def test_position_hold_rotates_error_into_heading_frame(model):
    # GIVEN the vehicle 1 m north of and 0.5 m below the hold point, heading east
    c = ctl(model, "rates")
    vs = hover_state(x_m=1.0, z_m=-9.5, yaw_rad=math.pi / 2)
    hold = HoldPoint(0.0, 0.0, -10.0, math.pi / 2)
    _, out = c.step(c.initial_state(vs), vs, Reference(), Injection(), DT, hold)
    # THEN move south = to the right (v > 0), and up (w < 0), kp = 0.4
    s = out.status
    assert s.u_cmd_m_s == pytest.approx(0.0, abs=1e-12)
    assert s.v_cmd_m_s == pytest.approx(0.4 * 1.0)
    assert s.w_cmd_m_s == pytest.approx(-0.4 * 0.5)
    # WHEN in the excitation phase THEN the position feedback is off: commands = reference
    _, out = c.step(
        c.initial_state(vs), vs, Reference(0.3, 0.0, 0.1), Injection(), DT, hold, excite=True
    )
    assert (out.status.u_cmd_m_s, out.status.v_cmd_m_s, out.status.w_cmd_m_s) == (0.3, 0.0, 0.1)


def test_velocity_command_saturates_at_limits(model):
    c = ctl(model, "torque")
    vs = hover_state(x_m=-30.0, y_m=-40.0, z_m=0.0)  # 50 m off horizontally, 10 m low
    _, out = c.step(c.initial_state(vs), vs, Reference(), Injection(), DT, HOLD)
    s = out.status
    assert math.hypot(s.u_cmd_m_s, s.v_cmd_m_s) == pytest.approx(2.0)
    assert s.u_cmd_m_s / s.v_cmd_m_s == pytest.approx(30.0 / 40.0)
    assert s.w_cmd_m_s == -1.5 and s.sat_velocity


def test_yaw_reference_is_trim_plus_offset_and_takes_the_short_way(model):
    # trim yaw 179 deg, offset +10 deg -> -171 deg: turn through 180, positive yaw rate
    c = ctl(model, "rates")
    vs = hover_state(yaw_rad=math.radians(179.0))
    hold = HoldPoint(0.0, 0.0, -10.0, math.radians(179.0))
    st = c.initial_state(vs, hold)
    st, out = c.step(st, vs, Reference(yaw_offset_rad=math.radians(10.0)), Injection(), DT, hold)
    assert out.status.yaw_ref_rad == pytest.approx(math.radians(-171.0))
    for _ in range(50):
        st, out = c.step(
            st, vs, Reference(yaw_offset_rad=math.radians(10.0)), Injection(), DT, hold
        )
    assert out.command.yaw_rate_rad_s > 0.05


# --------------------------------------------------------------------------- lifecycle


@pytest.mark.parametrize("stage", STAGES)
def test_initial_state_is_bumpless(model, stage):
    # GIVEN a vehicle hovering tilted (trim against wind), turning slowly, at thrust 0.45
    vs = hover_state(
        roll_rad=0.05, pitch_rad=-0.08, yaw_rad=0.7, p_rad_s=0.02, q_rad_s=-0.01, r_rad_s=0.03
    )
    hold = HoldPoint.at(vs)
    c = ctl(model, stage)
    st = c.initial_state(vs, hold, thrust=0.45)
    _, out = c.step(st, vs, Reference(), Injection(), DT, hold)
    # THEN the first tilt command is the current attitude and the first thrust 0.45
    assert out.status.pitch_cmd_rad == pytest.approx(-0.08, abs=1e-9)
    assert out.status.roll_cmd_rad == pytest.approx(0.05, abs=1e-9)
    assert out.command.thrust == pytest.approx(0.45, abs=1e-9)
    if stage == "rates":
        # the first rate setpoint is the current body rate
        cmd = out.command
        rates = (cmd.roll_rate_rad_s, cmd.pitch_rate_rad_s, cmd.yaw_rate_rad_s)
        assert rates == pytest.approx((0.02, -0.01, 0.03), abs=1e-12)


@pytest.mark.parametrize("stage", STAGES)
def test_step_is_pure_and_replayable(model, stage):
    c = ctl(model, stage)
    rng = np.random.default_rng(3)
    vs_list = [
        hover_state(roll_rad=a, pitch_rad=b, p_rad_s=cc, vx_m_s=d, z_m=-10 + e)
        for a, b, cc, d, e in rng.normal(0, 0.05, (50, 5))
    ]
    st0 = c.initial_state(vs_list[0])
    ref, inj = Reference(0.2, -0.1, 0.05, 0.1), Injection(0.01, -0.02, 0.0, 0.01)

    def run():
        st, outs = st0, []
        for vs in vs_list:
            st, out = c.step(st, vs, ref, inj, DT, HOLD)
            outs.append((out.command, out.status))
        return st, outs

    a, b = run(), run()
    assert a == b
    # replay one tick from the logged state gives the logged output
    st, _ = c.step(st0, vs_list[0], ref, inj, DT, HOLD)
    assert c.step(st, vs_list[1], ref, inj, DT, HOLD)[1].command == a[1][1][0]


def test_reset_integrators_keeps_filters(model):
    st = ControllerState(
        u_f_m_s=0.3, i_u=1.0, i_w=-2.0, roll_f_rad=0.1, i_roll=0.5, z_roll=0.2, ticks=7
    )
    st2 = Controller.reset_integrators(st)
    assert (st2.u_f_m_s, st2.roll_f_rad, st2.ticks) == (0.3, 0.1, 7)
    assert st2.i_u == st2.i_w == st2.i_roll == st2.z_roll == 0.0


# --------------------------------------------------------------------------- injection, saturation


@pytest.mark.parametrize("stage", STAGES)
def test_injection_is_added_at_the_output_stage(model, stage):
    c = ctl(model, stage)
    vs = hover_state(q_rad_s=0.01)
    st = c.initial_state(vs)
    _, base = c.step(st, vs, Reference(), Injection(), DT, HOLD)
    _, exc = c.step(st, vs, Reference(), Injection(0.05, -0.1, 0.02, 0.03), DT, HOLD)
    b, e = base.command, exc.command
    diff = np.subtract(
        [e.__getattribute__(f) for f in b.__slots__], [b.__getattribute__(f) for f in b.__slots__]
    )
    assert_allclose(diff, [0.05, -0.1, 0.02, 0.03], atol=1e-12)


def test_injection_clip_sets_flag_and_holds_the_integrator(model):
    # GIVEN a pitch error that the integrator would grow (pitch below its filtered command)
    c = ctl(model, "torque")
    vs = hover_state(pitch_rad=-0.05)
    st = replace(c.initial_state(hover_state()), i_pitch=0.01)
    # WHEN an injection drives the pitch torque past max_torque in the error's direction
    st2, out = c.step(st, vs, Reference(), Injection(pitch=5.0), DT, HOLD)
    # THEN the torque is clipped at 1, flagged, and the pitch integrator does not move
    assert out.command.pitch == 1.0 and out.status.sat_pitch
    assert st2.i_pitch == 0.01
    # and without the clip it integrates e = pitch_f - pitch = 0.05
    st3, out = c.step(st, vs, Reference(), Injection(), DT, HOLD)
    assert not out.status.sat_pitch and st3.i_pitch == pytest.approx(0.01 + 0.05 * DT)


def test_torque_clip_uses_max_torque(model):
    cfg = replace(ControllerConfig(), limits=replace(ControllerLimits(), max_torque=0.2))
    c = ctl(model, "torque", cfg)
    vs = hover_state(p_rad_s=-10.0)  # kd * 10 = 200 rad/s^2 > 0.2 * L_d
    _, out = c.step(c.initial_state(hover_state()), vs, Reference(), Injection(), DT, HOLD)
    assert out.command.roll == 0.2 and out.status.sat_roll


def test_rate_setpoints_clip_at_max_rates(model):
    c = ctl(model, "rates")
    vs = hover_state()
    hold = HoldPoint(0.0, 0.0, -10.0, 0.0)
    # big errors: roll filter 1 rad ahead (kd * 1 = 20 rad/s > 220 deg/s), yaw filter turning fast
    st = replace(c.initial_state(vs, hold), roll_f_rad=1.0, yaw_f_dot_rad_s=-5.0)
    _, out = c.step(st, vs, Reference(), Injection(), DT, hold)
    assert out.command.roll_rate_rad_s == pytest.approx(math.radians(220.0))
    assert out.command.yaw_rate_rad_s == pytest.approx(-math.radians(120.0))
    assert out.status.sat_roll and out.status.sat_yaw_rate_cmd


# --------------------------------------------------------------------------- non-finite, dt


@pytest.mark.parametrize("stage", STAGES)
@pytest.mark.parametrize("where", ["vehicle", "ref", "inj", "hold", "dt", "state"])
def test_non_finite_input_gives_flagged_finite_fallback_and_no_exception(model, stage, where):
    c = ctl(model, stage)
    vs, ref, inj, hold, dt = hover_state(), Reference(), Injection(), HOLD, DT
    st = c.initial_state(vs)
    st, _ = c.step(st, vs, ref, inj, dt, hold)  # one good tick: last thrust = hover
    if where == "vehicle":
        vs = replace(vs, roll_rad=math.nan)
    elif where == "ref":
        ref = Reference(u_m_s=math.inf)
    elif where == "inj":
        inj = Injection(thrust=-math.inf)
    elif where == "hold":
        hold = HoldPoint(0.0, math.nan, -10.0, 0.0)
    elif where == "dt":
        dt = math.nan
    else:
        st = replace(st, i_pitch=math.nan)  # a corrupted replayed state
    st2, out = c.step(st, vs, ref, inj, dt, hold)
    assert not out.finite and out.fault
    assert st2 is st  # not advanced
    vals = [getattr(out.command, f) for f in out.command.__slots__]
    assert vals[:3] == [0.0, 0.0, 0.0] and vals[3] == pytest.approx(HOVER)
    if where == "vehicle":
        assert "vehicle.roll_rad" in out.fault
    if where == "hold":
        assert "hold.y_m" in out.fault


def test_negative_dt_is_a_fault_and_tiny_or_huge_dt_is_clamped(model):
    c = ctl(model, "torque")
    vs = hover_state()
    st = c.initial_state(vs)
    assert not c.step(st, vs, Reference(), Injection(), -0.001, HOLD)[1].finite
    _, out = c.step(st, vs, Reference(), Injection(), 0.0, HOLD)
    assert out.finite and out.status.dt_clamped and out.status.dt_s == DT_MIN_S
    _, out = c.step(st, vs, Reference(), Injection(), 1.0, HOLD)
    assert out.finite and out.status.dt_clamped and out.status.dt_s == DT_MAX_S


def test_wrong_input_type_is_a_flagged_fault_not_an_exception(model):
    c = ctl(model, "rates")
    st = c.initial_state(hover_state())
    st2, out = c.step(st, None, Reference(), Injection(), DT, HOLD)  # type: ignore[arg-type]
    assert not out.finite and "exception" in out.fault and st2 is st


def test_constructor_rejects_bad_stage_and_hover_thrust(model):
    with pytest.raises(ValueError):
        Controller(ControllerConfig(), model, 0.4, output="attitude")
    with pytest.raises(ValueError):
        Controller(ControllerConfig(), model, 1.5)


# --------------------------------------------------------------------------- log records


def test_status_records_have_the_flight_log_fields(model):
    # /reference and /controller required properties (flightlog/schemas.py)
    c = ctl(model, "rates")
    vs = hover_state()
    _, out = c.step(c.initial_state(vs), vs, Reference(), Injection(), DT, HOLD)
    ref_keys = {
        "u_m_s",
        "v_m_s",
        "w_m_s",
        "yaw_rad",
        "roll_rad",
        "pitch_rad",
        "u_f_m_s",
        "v_f_m_s",
        "w_f_m_s",
        "roll_f_rad",
        "pitch_f_rad",
        "yaw_f_rad",
    }
    assert ref_keys <= set(out.status.reference)
    internals = out.status.internals
    assert {
        "nu_roll",
        "nu_pitch",
        "nu_yaw",
        "nu_w",
        "integrators",
        "saturated",
        "roll_cmd_rad",
        "pitch_cmd_rad",
        "yaw_rate_cmd_rad_s",
    } <= set(internals)
    assert {"roll", "pitch", "yaw", "w", "u", "v"} <= set(internals["integrators"])
    assert {"roll", "pitch", "yaw", "thrust", "tilt", "rates"} <= set(internals["saturated"])
    assert all(isinstance(v, bool) for v in internals["saturated"].values())


def test_control_package_imports_only_the_core():
    allowed = {"config", "model", "state", "errors", "geometry"}
    for path in (Path(__file__).parents[1] / "antx_offboard" / "control").glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level >= 2:
                assert (node.module or "").split(".")[0] in allowed, f"{path.name}: {node.module}"
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                assert not (node.module or "").startswith("antx_offboard."), path.name
            elif isinstance(node, ast.Import):
                for a in node.names:
                    assert a.name.split(".")[0] in {"math", "dataclasses", "typing"}, (
                        f"{path.name}: {a.name}"
                    )
