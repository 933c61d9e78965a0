"""PX4 behaviour of the emulator over real UDP: arming, offboard rules, hover, take-off, landing.

Lockstep runs with a pymavlink controller that answers every ATTITUDE (see
tests/mav_client.py LockstepClient); expected numbers come from PX4's documented
behaviour and parameter defaults, and from the thesis model by hand (hover thrust g/|Z_d|).
"""

import math

import pytest
from mav_client import emulator_rig
from pymavlink.dialects.v20 import common as M

G = 9.80665
Z_D = -23.748                       # configs/models/antx.yaml, Table 4
HOVER = G / abs(Z_D)                # 0.41295...

OFFBOARD = 6 << 16
POSCTL = 3 << 16
LOITER = (4 << 16) | (3 << 24)
TAKEOFF = (4 << 16) | (2 << 24)
LAND = (4 << 16) | (6 << 24)
ACCEPTED, TEMP_REJECTED = 0, 1


@pytest.fixture
def rig():
    """(controller on the offboard link, GCS client, emulator) in lockstep on free ports."""
    with emulator_rig(seed=3) as r:
        yield r


def _statustext(client, since, needle, timeout=3.0):
    return client.wait_type("STATUSTEXT", lambda m: needle.lower() in m.text.lower(), timeout, since)


def test_boot_state_heartbeat_encoding(rig):
    ctl, gcs, emu = rig
    hb = ctl.client.wait_type("HEARTBEAT", timeout=5)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.custom_mode == LOITER                      # PX4 boots in AUTO.LOITER
    assert hb.base_mode == 1 | 4 | 8 | 16                # 29: custom + auto + guided + stabilize
    assert hb.system_status == M.MAV_STATE_STANDBY
    ctl.wait_until(lambda c: c.landed_state == M.MAV_LANDED_STATE_ON_GROUND, 5)


def test_arming_refused_until_ready_then_accepted(rig):
    ctl, gcs, emu = rig
    ctl.wait_sim(0.05)
    since = gcs.mark()
    ack = gcs.arm()
    assert ack.result == TEMP_REJECTED                    # estimator still initialising
    assert (ack.target_system, ack.target_component) == (255, 190)     # back to the sender
    _statustext(gcs, since, "Arming denied")
    ctl.wait_sim(1.2)
    ack = gcs.arm()
    assert ack.result == ACCEPTED
    ctl.wait_until(lambda c: c.armed and c.base_mode == 128 | 29 and c.status == M.MAV_STATE_ACTIVE, 5)


def test_arming_refused_in_land_mode(rig):
    ctl, gcs, emu = rig
    ctl.wait_sim(1.2)
    assert gcs.command(M.MAV_CMD_NAV_LAND).result == ACCEPTED
    since = gcs.mark()
    assert gcs.arm().result == TEMP_REJECTED
    _statustext(gcs, since, "not suitable")
    # the 21196 magic forces it, as PX4
    assert gcs.arm(force=True).result == ACCEPTED


def test_offboard_refused_without_stream_and_accepted_with_it(rig):
    ctl, gcs, emu = rig
    ctl.streaming = False                                 # no setpoints at all (free-running)
    ctl.wait_sim(1.2, timeout=10)
    since = gcs.mark()
    assert gcs.set_mode(6).result == TEMP_REJECTED
    _statustext(gcs, since, "offboard")
    ctl.streaming = True
    ctl.wait_until(lambda c: c.last_sp_t > 1.3, 10)
    assert ctl.client.set_mode(6).result == ACCEPTED
    ctl.wait_until(lambda c: c.mode == OFFBOARD, 5)
    # armed in OFFBOARD with body-rate setpoints: base_mode = custom | armed only (no stabilize)
    assert ctl.client.arm().result == ACCEPTED
    ctl.wait_until(lambda c: c.armed and c.base_mode == 129, 5)


def test_arming_refused_in_offboard_when_stream_stopped(rig):
    ctl, gcs, emu = rig
    ctl.wait_sim(1.2)
    assert ctl.client.set_mode(6).result == ACCEPTED
    ctl.streaming = False
    t_stop = ctl.last_sp_t
    ctl.wait_sim(t_stop + 1.2, timeout=10)               # older than COM_OF_LOSS_T = 1 s
    since = gcs.mark()
    assert gcs.arm().result == TEMP_REJECTED
    _statustext(gcs, since, "offboard")


def _take_off_offboard(ctl, alt=2.0):
    """Arm in OFFBOARD with rate setpoints and climb to ``alt`` with a P loop on vz."""
    ctl.wait_sim(1.2)
    ctl.thrust = 0.0
    assert ctl.client.set_mode(6).result == ACCEPTED
    assert ctl.client.arm().result == ACCEPTED

    def climb(c):
        c.thrust = min(0.7, max(0.0, HOVER + 0.1 * (c.z + alt) + 0.15 * c.vz))
        return c.setpoint()

    ctl.policy = climb
    ctl.wait_until(lambda c: c.z < -alt + 0.05 and abs(c.vz) < 0.03, 30, "climb")


def test_stream_loss_fails_over_after_com_of_loss_t_and_resumes(rig):
    ctl, gcs, emu = rig
    _take_off_offboard(ctl)
    ctl.wait_until(lambda c: c.mode == OFFBOARD and c.status == M.MAV_STATE_ACTIVE, 5)
    since = gcs.mark()
    ctl.streaming = False
    t_stop = ctl.last_sp_t
    # GIVEN the stream stopped WHEN COM_OF_LOSS_T (1 s) passes THEN Position mode, CRITICAL
    ctl.wait_until(lambda c: c.mode == POSCTL, 15, "failover")
    first = gcs.wait_type("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.custom_mode == POSCTL, 5, since)
    assert first.system_status == M.MAV_STATE_CRITICAL
    snap = emu.vehicle()
    assert snap["failsafe"] and snap["user_mode"] == "OFFBOARD"
    lost_at = emu.call(lambda e: e.core.vehicle.t_s)
    assert lost_at >= t_stop + 1.0
    _statustext(gcs, since, "Failsafe activated")
    # POSCTL holds altitude while failed over
    ctl.wait_sim(ctl.t + 1.0, timeout=15)
    assert abs(ctl.z + 2.0) < 0.5
    # WHEN the stream resumes THEN back to OFFBOARD by itself within a few hundred ms
    ctl.streaming = True
    t_resume = ctl.t
    ctl.wait_until(lambda c: c.mode == OFFBOARD and c.status == M.MAV_STATE_ACTIVE, 5, "return to offboard")
    assert ctl.t - t_resume < 1.2               # next HEARTBEAT (1 Hz) already shows it
    assert emu.vehicle()["mode"] == "OFFBOARD"


def test_exact_failover_time(rig):
    ctl, gcs, emu = rig
    _take_off_offboard(ctl)
    ctl.streaming = False
    t_stop = ctl.last_sp_t
    ctl.wait_until(lambda c: emu.vehicle()["mode"] == "POSCTL", 15)
    log = emu.call(lambda e: list(e.core.vehicle.mode_log))
    t_fail = [t for t, m in log if m == "POSCTL"][-1]
    # the last setpoint arrived in the frame after t_stop's ATTITUDE (stamped on arrival)
    assert t_stop + 1.0 <= t_fail <= t_stop + 1.0 + 0.02


def test_operator_mode_change_ends_offboard_for_good(rig):
    ctl, gcs, emu = rig
    _take_off_offboard(ctl)
    ctl.streaming = False
    ctl.wait_until(lambda c: c.mode == POSCTL, 15)
    assert gcs.set_mode(4, 3).result == ACCEPTED          # operator: Hold
    ctl.wait_until(lambda c: c.mode == LOITER, 5)
    ctl.streaming = True
    ctl.wait_sim(ctl.t + 2.0, timeout=15)
    assert ctl.mode == LOITER and emu.vehicle()["user_mode"] == "AUTO.LOITER"


def test_hover_thrust_holds_altitude_and_rates_are_tracked(rig):
    ctl, gcs, emu = rig
    _take_off_offboard(ctl)
    # GIVEN settled hover WHEN the thrust is g/|Z_d| with zero rates for 10 s THEN |dz| < 0.1 m
    ctl.policy = None
    ctl.rates = (0.0, 0.0, 0.0)
    ctl.thrust = HOVER
    t0, z0 = ctl.t, ctl.z
    ctl.wait_sim(t0 + 10.0, timeout=30)
    assert abs(ctl.z - z0) < 0.1
    # the hover thrust parameter is the model's, rounded like a tuned PX4 parameter
    gcs_since = gcs.mark()
    gcs.send(M.MAVLink_param_request_read_message(1, 1, b"MPC_THR_HOVER", -1))
    pv = gcs.wait_type("PARAM_VALUE", lambda m: m.param_id == "MPC_THR_HOVER", 5, gcs_since)
    assert pv.param_value == pytest.approx(round(HOVER, 2))
    # WHEN a roll-rate setpoint of 0.3 rad/s THEN the PX4-like rate loop tracks it
    ctl.rates = (0.3, 0.0, 0.0)
    t1 = ctl.t
    ctl.wait_sim(t1 + 0.4)
    assert ctl.p == pytest.approx(0.3, abs=0.05)
    ctl.rates = (0.0, 0.0, 0.0)


def test_takeoff_reaches_mis_takeoff_alt_and_holds(rig):
    ctl, gcs, emu = rig
    ctl.wait_sim(1.2)
    assert gcs.arm().result == ACCEPTED
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan).result == ACCEPTED
    ctl.wait_until(lambda c: c.mode == TAKEOFF or c.mode == LOITER, 5)
    ctl.wait_until(lambda c: c.mode == LOITER, 20, "takeoff complete")
    ctl.wait_sim(ctl.t + 4.0, timeout=20)
    assert ctl.z == pytest.approx(-2.5, abs=0.1)            # MIS_TAKEOFF_ALT
    gp = ctl.client.wait_type("GLOBAL_POSITION_INT", timeout=5)
    assert gp.relative_alt / 1000 == pytest.approx(2.5, abs=0.1)


def test_land_lands_and_disarms(rig):
    ctl, gcs, emu = rig
    ctl.wait_sim(1.2)
    assert gcs.arm().result == ACCEPTED
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan).result == ACCEPTED
    ctl.wait_until(lambda c: c.mode == LOITER and c.z < -2.3, 20)
    since = gcs.mark()
    assert gcs.command(M.MAV_CMD_NAV_LAND).result == ACCEPTED
    ctl.wait_until(lambda c: c.mode == LAND, 5)
    ctl.wait_until(lambda c: c.landed_state == M.MAV_LANDED_STATE_LANDING, 5)
    t_land = ctl.t
    ctl.wait_until(lambda c: not c.armed, 30, "auto-disarm after landing")
    # 2.5 m at MPC_LAND_SPEED 0.7 m/s, then COM_DISARM_LAND 2 s
    assert 2.5 / 0.7 + 2.0 - 0.5 < ctl.t - t_land < 2.5 / 0.7 + 2.0 + 2.5
    assert abs(ctl.z) < 0.05 and ctl.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    _statustext(gcs, since, "Disarmed by landing", timeout=5)


def test_auto_disarm_after_arming_without_takeoff(rig):
    ctl, gcs, emu = rig
    ctl.wait_sim(1.2)
    assert gcs.arm().result == ACCEPTED
    t_arm = ctl.t
    since = gcs.mark()
    ctl.wait_until(lambda c: c.armed, 5)
    ctl.wait_until(lambda c: not c.armed, 30, "preflight auto-disarm")
    assert 10.0 - 0.1 <= ctl.t - t_arm <= 10.0 + 1.5        # COM_DISARM_PRFLT
    _statustext(gcs, since, "auto preflight", timeout=5)


def test_disarm_in_air_needs_force(rig):
    ctl, gcs, emu = rig
    _take_off_offboard(ctl)
    assert gcs.arm(False).result == TEMP_REJECTED           # not landed
    assert gcs.arm(False, force=True).result == ACCEPTED    # 21196: kill in the air
    ctl.wait_until(lambda c: not c.armed, 5)
    ctl.policy = None
    ctl.wait_until(lambda c: c.z > -0.01, 20, "fall")       # motors off: it drops to the ground


def test_velocity_setpoints_in_offboard(rig):
    ctl, gcs, emu = rig
    ctl.wait_sim(1.2)

    def climb_velocity(c):
        # SET_POSITION_TARGET_LOCAL_NED, velocity only (type_mask ignores position, accel, yaw)
        return M.MAVLink_set_position_target_local_ned_message(
            c.t_ms, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b0000_1101_1100_0111, 0, 0, 0, 0.0, 0.0, -1.0,
            0, 0, 0, 0, 0)

    ctl.policy = climb_velocity
    ctl.wait_sim(1.4)
    assert ctl.client.set_mode(6).result == ACCEPTED
    assert ctl.client.arm().result == ACCEPTED
    ctl.wait_until(lambda c: c.base_mode == 128 | 1 | 16, 5)  # offboard velocity: attitude controlled
    ctl.wait_sim(ctl.t + 4.0, timeout=20)
    assert ctl.vz == pytest.approx(-1.0, abs=0.1)


def test_attitude_and_torque_setpoints(rig):
    ctl, gcs, emu = rig
    _take_off_offboard(ctl)
    q = [math.cos(0.05), math.sin(0.05), 0.0, 0.0]          # roll 0.1 rad

    def attitude(c):
        # SET_ATTITUDE_TARGET with attitude + thrust (body rates ignored: type_mask 7)
        return M.MAVLink_set_attitude_target_message(c.t_ms, 1, 1, 7, q, 0, 0, 0, HOVER / math.cos(0.1))

    ctl.policy = attitude
    t0 = ctl.t
    ctl.wait_until(lambda c: c.base_mode == 128 | 1 | 16, 5)      # attitude controlled
    ctl.wait_sim(t0 + 1.5)
    att = ctl.client.wait_type("ATTITUDE", timeout=5)
    assert att.roll == pytest.approx(0.1, abs=0.01) and abs(att.pitch) < 0.01

    def torque(c):
        # SET_ACTUATOR_CONTROL_TARGET group 0: roll, pitch, yaw, thrust (PX4 <= 1.13 offboard)
        return M.MAVLink_set_actuator_control_target_message(c.t_ms * 1000, 0, 1, 1,
                                                             [-0.5 * c.p, -0.5 * c.q, -0.5 * c.r, 0.5, 0, 0, 0, 0])

    ctl.policy = torque
    t1 = ctl.t
    ctl.wait_until(lambda c: c.base_mode == 128 | 1, 5)
    ctl.wait_sim(t1 + 1.0)
    assert ctl.vz < -0.5                                      # thrust 0.5 > hover: climbing
    kinds = emu.stats()["links"]["offboard"]["setpoint_kinds"]
    assert kinds["attitude"] > 100 and kinds["torque"] > 50


def _hand_back_and_stop_streaming(ctl):
    """The daemon's hand-back: DO_SET_MODE AUTO.LOITER from the controller's own frame, and no
    setpoint after it (runtime/daemon.py ``_handback``)."""
    handed = {}

    def policy(c):
        if "t" not in handed:
            handed["t"] = c.t
            c.client.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0))
            c.streaming = False
            return None
        return c.setpoint()

    ctl.policy = policy
    ctl.wait_until(lambda c: "t" in handed, 10, "hand-back")
    return handed["t"]


def test_a_hand_back_ends_the_lockstep_wait_and_the_clock_runs_on():
    # GIVEN a lockstep controller flying OFFBOARD (climbed to 2 m), emulator free-run speed x50
    with emulator_rig(seed=3, free_run_speed=50.0) as (ctl, gcs, emu):
        _take_off_offboard(ctl)
        assert emu.stats()["lockstep"]["timeouts"] == 0
        # WHEN it hands back to AUTO.LOITER and stops streaming in the same frame
        t_handback = _hand_back_and_stop_streaming(ctl)
        ctl.wait_until(lambda c: c.mode == LOITER, 10, "LOITER")
        # THEN the emulator never waits out its 1 s lockstep time-out: the command that took
        # the vehicle out of OFFBOARD ended the frame's wait (before: one time-out, 1 s stalled)
        ctl.wait_sim(t_handback + 4.0, timeout=20)
        st = emu.stats()["lockstep"]
        assert st["timeouts"] == 0, st
        # ... and PX4 flies on without setpoints (LOITER holds the 2 m)
        assert abs(ctl.z + 2.0) < 0.5
        assert ctl.last_sp_t <= t_handback


def _sim_over_wall(ctl, sim_s: float) -> float:
    """Vehicle seconds per wall second over the next ``sim_s`` of vehicle time."""
    import time

    ctl.wait_sim(ctl.t + 0.05, timeout=10)
    t0_wall, t0_sim = time.monotonic(), ctl.t
    ctl.wait_sim(t0_sim + sim_s, timeout=30)
    return (ctl.t - t0_sim) / (time.monotonic() - t0_wall)


def test_after_a_controller_stopped_streaming_the_clock_runs_at_the_free_run_speed():
    # GIVEN a lockstep emulator asked to free-run at x50 and a controller that streamed from
    # t = 0 and stops at 1 s, never in OFFBOARD (nobody steers the vehicle after that)
    with emulator_rig(seed=3, free_run_speed=50.0) as (ctl, gcs, emu):
        ctl.wait_sim(1.0, timeout=10)
        ctl.streaming = False
        # WHEN the next 10 s of vehicle time pass (after the one 1 s time-out)
        speed = _sim_over_wall(ctl, 10.0)
        # THEN far faster than real time: a lower bound only (x2 where x50 was asked; the
        # emulator alone runs x20-x40 here), never an upper bound on a wall-clock wait
        assert speed > 2.0, speed
        assert emu.stats()["lockstep"]["timeouts"] == 1


def test_before_any_controller_streamed_the_clock_runs_in_real_time():
    # GIVEN free-run speed x50 and nobody streaming (a ground station's session, or a
    # controller still setting up: its wall-clock command time-outs must keep their meaning)
    with emulator_rig(seed=3, free_run_speed=50.0, streaming=False) as (ctl, gcs, emu):
        ctl.wait_sim(0.5, timeout=10)            # the t = 0 frame waited out its 1 s time-out
        # THEN real time, not x50: a lower bound on the pacing. It is absolute (the n-th frame
        # of the free run at n steps after its start), so a stall before the window is caught
        # up within it: 1.1 failed once under the whole suite's load; x50 is what it rules out
        assert _sim_over_wall(ctl, 1.0) < 1.5
        assert emu.stats()["lockstep"]["timeouts"] == 1


def test_a_controller_lost_in_offboard_still_free_runs_in_real_time():
    # GIVEN free-run speed x50 and a controller flying OFFBOARD
    with emulator_rig(seed=3, free_run_speed=50.0) as (ctl, gcs, emu):
        _take_off_offboard(ctl)
        # WHEN its stream stops without a hand-back (a crashed controller)
        ctl.streaming = False
        t_stop = ctl.last_sp_t
        ctl.wait_until(lambda c: c.mode == POSCTL, 15, "failover")
        # THEN after the 1 s time-out the clock runs in real time, not x50: PX4's
        # COM_OF_LOSS_T (1 s) and the controller's wall-clock timers keep their meaning.
        # Checked by the lower bound that holds: 1 s of vehicle time took at least the
        # real-time pacing's 1 s (minus one frame), never an upper bound.
        import time

        ctl.wait_sim(ctl.t + 0.1, timeout=10)
        t0_wall, t0_sim = time.monotonic(), ctl.t
        ctl.wait_sim(t0_sim + 1.0, timeout=10)
        assert time.monotonic() - t0_wall >= 0.9
        assert emu.stats()["lockstep"]["timeouts"] == 1
        assert emu.vehicle()["user_mode"] == "OFFBOARD" and t_stop > 0


def test_the_start_hold_keeps_t0_for_a_controller_still_setting_up():
    # GIVEN a lockstep emulator whose t = 0 frame waits up to 5 s, and a controller that
    # sets up first (silent; what fly --lockstep's daemon does: parameters, intervals)
    with emulator_rig(seed=3, start_hold_s=5.0, streaming=False) as (ctl, gcs, emu):
        # WHEN its set-up outlasts the ordinary 1 s time-out: two repeated t = 0 HEARTBEATs
        # (one each wall second while the frame waits) and a parameter answered meanwhile
        hb = [ctl.client.wait_type("HEARTBEAT", lambda m: m.get_srcComponent() == 1, 5, since=0)]
        for _ in range(2):
            hb.append(ctl.client.wait_type("HEARTBEAT", lambda m: m.get_srcComponent() == 1, 5,
                                           since=ctl.client.mark()))
        ctl.client.send(M.MAVLink_param_request_read_message(1, 1, b"MPC_THR_HOVER", -1))
        ctl.client.wait_type("PARAM_VALUE", timeout=5)
        assert ctl.t == 0.0 and emu.call(lambda e: e.core.vehicle.t_s) == 0.0
        # THEN its first setpoint still answers the t = 0 frame: no time-out, locked from t = 0
        ctl.streaming = True
        ctl.client.send(ctl.setpoint())
        ctl.wait_sim(0.5, timeout=10)
        assert emu.stats()["lockstep"]["timeouts"] == 0
