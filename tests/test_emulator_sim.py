"""Pure pieces under the emulator: the PX4-like cascade (sim/px4.py), wind (sim/wind.py),
PX4 mode encoding and the fault/wind spec grammar. Expected values by hand from PX4's
equations (AttitudeControl.cpp, PositionControl.cpp, ControlMath.cpp) and MIL-F-8785C."""

import math
import random
import statistics

import pytest

from antx_offboard.emulator.faults import parse_fault, parse_wind
from antx_offboard.emulator.modes import base_mode_flags, mode_from_custom, parse_mode
from antx_offboard.geometry import euler_to_quat, quat_to_euler
from antx_offboard.sim.px4 import (
    CascadeGains,
    PositionControl,
    attitude_control,
    quat_from_thrust_yaw,
)
from antx_offboard.sim.wind import Gust, Wind, WindParams, from_direction
from antx_offboard.vocab import Px4Mode

GAINS = CascadeGains(hover_thrust=0.41)


def test_attitude_control_zero_error_gives_zero_rates():
    q = euler_to_quat(0.1, -0.2, 1.0)
    assert attitude_control(q, q, GAINS) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_attitude_control_roll_error_is_p_times_error():
    # q_e = rotation of 0.1 rad about x: 2*imag = 2 sin(0.05); rate = MC_ROLL_P * that
    rates = attitude_control(euler_to_quat(0, 0, 0), euler_to_quat(0.1, 0, 0), GAINS)
    assert rates == pytest.approx((6.5 * 2 * math.sin(0.05), 0.0, 0.0), abs=1e-9)


def test_attitude_control_yaw_error_is_weighted():
    # pure yaw error 0.5 rad: the reduced attitude equals q, yaw is scaled by MC_YAW_WEIGHT 0.4
    rates = attitude_control(euler_to_quat(0, 0, 0), euler_to_quat(0, 0, 0.5), GAINS)
    assert rates == pytest.approx((0.0, 0.0, 2.8 * 2 * math.sin(0.4 * 0.25)), abs=1e-9)


def test_attitude_control_rates_are_limited():
    rates = attitude_control(euler_to_quat(0, 0, 0), euler_to_quat(1.2, 0, 0), GAINS)
    assert rates[0] == pytest.approx(math.radians(220.0))


def test_thrust_vector_to_attitude():
    q, t = quat_from_thrust_yaw((0.0, 0.0, -0.41), 0.0)
    assert q == pytest.approx((1, 0, 0, 0), abs=1e-12) and t == pytest.approx(0.41)
    q, _ = quat_from_thrust_yaw((0.0, 0.0, -0.5), math.pi / 2)
    assert quat_to_euler(*q) == pytest.approx((0.0, 0.0, math.pi / 2), abs=1e-9)
    # thrust tilted north: nose down by atan(0.1/0.4)
    q, t = quat_from_thrust_yaw((0.1, 0.0, -0.4), 0.0)
    roll, pitch, yaw = quat_to_euler(*q)
    assert (roll, yaw) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert pitch == pytest.approx(-math.atan2(0.1, 0.4)) and t == pytest.approx(math.hypot(0.1, 0.4))


def test_position_control_at_setpoint_gives_hover_thrust_level():
    pc = PositionControl(GAINS)
    q, thrust, vsp = pc.update((1.0, 2.0, -3.0), (0.0, 0.0, 0.0), 0.004, (1.0, 2.0, -3.0), (None, None, None), 0.3)
    assert thrust == pytest.approx(0.41) and vsp == pytest.approx((0, 0, 0))
    assert quat_to_euler(*q) == pytest.approx((0.0, 0.0, 0.3), abs=1e-9)


def test_position_control_velocity_limits_and_tilt_limit():
    pc = PositionControl(GAINS)
    _, _, vsp = pc.update((0, 0, 0), (0, 0, 0), 0.004, (100.0, 0.0, -100.0), (None, None, None), 0.0)
    assert vsp == pytest.approx((12.0, 0.0, -3.0))            # MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP
    q, _, _ = pc.update((0, 0, 0), (0, 0, 0), 0.004, (None, None, None), (100.0, 0.0, 0.0), 0.0)
    _, pitch, _ = quat_to_euler(*q)
    assert pitch == pytest.approx(-math.radians(45.0), abs=1e-6)   # MPC_TILTMAX_AIR


def test_position_control_climb_thrust():
    # PositionControl::_accelerationControl: T = (a_z*hover/g - hover) along body z; a_z = -4*1
    pc = PositionControl(GAINS)
    _, thrust, _ = pc.update((0, 0, 0), (0, 0, 0), 0.004, (None, None, None), (0.0, 0.0, -1.0), 0.0)
    assert thrust == pytest.approx(0.41 + 4.0 * 1.0 * 0.41 / 9.80665, rel=1e-6)


def test_gust_is_one_minus_cosine():
    g = Gust(t_s=2.0, speed_m_s=4.0, duration_s=2.0, from_deg=90.0)   # from the east: blows west
    assert g.at(1.99) == (0.0, 0.0, 0.0) and g.at(4.01) == (0.0, 0.0, 0.0)
    assert g.at(3.0) == pytest.approx((0.0, -4.0, 0.0), abs=1e-12)
    assert g.at(2.5) == pytest.approx((0.0, -2.0, 0.0), abs=1e-12)   # V/2 (1 - cos(pi/2))


def test_wind_direction_convention():
    assert from_direction(3.0, 270.0) == pytest.approx((0.0, 3.0, 0.0), abs=1e-12)   # westerly -> east
    assert from_direction(3.0, 0.0) == pytest.approx((-3.0, 0.0, 0.0), abs=1e-12)


def test_turbulence_statistics_and_seed():
    def run(seed):
        w = Wind(WindParams(turbulence_sigma_m_s=0.5, turbulence_tau_s=0.5), random.Random(seed))
        out = []
        for _ in range(40000):
            w.step(0.01)
            out.append(w.at(0.0)[0])
        return out
    a = run(1)
    assert statistics.pstdev(a) == pytest.approx(0.5, rel=0.15)
    assert a == run(1) and a != run(2)


def test_px4_mode_numbers_and_base_mode():
    assert Px4Mode.OFFBOARD == 6 << 16
    assert Px4Mode.AUTO_LOITER == (4 << 16) | (3 << 24)
    assert Px4Mode.AUTO_LAND == (4 << 16) | (6 << 24)
    assert mode_from_custom(4, 0) == Px4Mode.AUTO_MISSION and mode_from_custom(4, 2) == Px4Mode.AUTO_TAKEOFF
    assert mode_from_custom(4, 9) is None and mode_from_custom(6, 0) == Px4Mode.OFFBOARD
    assert base_mode_flags(Px4Mode.POSCTL, False, False) == 81
    assert base_mode_flags(Px4Mode.AUTO_LOITER, False, False) == 29
    assert base_mode_flags(Px4Mode.OFFBOARD, True, False) == 129
    assert base_mode_flags(Px4Mode.OFFBOARD, True, True) == 145
    assert base_mode_flags(Px4Mode.ACRO, False, False) == 65
    assert parse_mode("hold") == Px4Mode.AUTO_LOITER and parse_mode("AUTO_LAND") == Px4Mode.AUTO_LAND
    assert mode_from_custom(4, 1) is None                     # AUTO.READY: not emulated
    with pytest.raises(ValueError, match="not emulated"):
        parse_mode("AUTO.READY")
    with pytest.raises(ValueError, match="unknown mode"):
        parse_mode("moon")


def test_spec_grammar():
    f = parse_fault("drop:5:2.5:gcs")
    assert (f.kind, f.t_s, f.duration_s, f.link) == ("drop", 5.0, 2.5, "gcs")
    f = parse_fault("gust:3:4:1.5:270")
    assert (f.t_s, f.value, f.duration_s, f.from_deg) == (3.0, 4.0, 1.5, 270.0)
    assert parse_fault("mode_switch:10:POSCTL").mode == Px4Mode.POSCTL
    assert parse_fault("delay:40").link == "offboard"
    for bad in ("loss", "loss:x", "loss:10:moon", "gust:1:2", "battery_sag:1", "teleport:1"):
        with pytest.raises(ValueError):
            parse_fault(bad)
    w = parse_wind("3@270,turb=0.4")
    assert w.steady_ned == pytest.approx((0.0, 3.0, 0.0), abs=1e-12) and w.turbulence_sigma_m_s == 0.4
    with pytest.raises(ValueError):
        parse_wind("3@270,gusty=1")


def test_mismatch_flies_a_drawn_model_and_reports_its_hover_thrust():
    from antx_offboard.emulator import EmulatorConfig, build_core

    nominal = build_core(EmulatorConfig(seed=1)).vehicle
    core = build_core(EmulatorConfig(seed=1, mismatch_sigmas=3.0))
    zd = core.vehicle.model.value("Z_d")
    assert zd != nominal.model.value("Z_d")
    assert core.vehicle.params["MPC_THR_HOVER"] == pytest.approx(round(9.80665 / abs(zd), 2))
    assert nominal.params["MPC_THR_HOVER"] == pytest.approx(0.41)
    # same seed, same draw
    assert build_core(EmulatorConfig(seed=1, mismatch_sigmas=3.0)).vehicle.model.values() == core.vehicle.model.values()


def test_loiter_holds_position_in_steady_wind_and_a_gust_pushes_it():
    # no sockets: the core stepped directly (GIVEN 3 m/s from the west, WHEN in AUTO.LOITER at
    # 2.5 m, THEN the position loop's integrator holds the point; a 4 m/s gust moves it, it returns)
    from antx_offboard.emulator import EmulatorConfig, build_core, parse_fault

    core = build_core(EmulatorConfig(wind="3@270", seed=2))
    core.start()
    v = core.vehicle
    for _ in range(300):
        core.step()
    assert v.arm() == 0 and v.takeoff(math.nan, 0.0) == 0
    for _ in range(250 * 20):
        core.step()
    s = v.truth
    assert v.nav == Px4Mode.AUTO_LOITER and abs(s.z_m + 2.5) < 0.15
    assert math.hypot(s.x_m, s.y_m) < 0.3
    core.add_fault(parse_fault(f"gust:{v.t_s + 0.5}:4:2:0"))       # from the north
    xs = []
    for _ in range(250 * 3):
        core.step()
        xs.append(v.truth.x_m)
    assert min(xs) < -0.1                                            # pushed south
    for _ in range(250 * 10):
        core.step()
    assert math.hypot(v.truth.x_m, v.truth.y_m) < 0.3

