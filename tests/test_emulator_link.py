"""The emulator's MAVLink side over real UDP: streams and their rates, SET_MESSAGE_INTERVAL,
REQUEST_MESSAGE, PING, SYS_STATUS health as MAVSDK reads it, parameters, robustness against
garbage, both links at once with forwarding, run-time faults, per-link counters.

Rates are counted in lockstep against the vehicle's own time stamps, so the expected counts are
exact PX4 default rates (mavlink_main.cpp, MAVLINK_MODE_ONBOARD / NORMAL), not wall-clock guesses.
"""

import struct

import pytest
from e2e import free_udp_port
from mav_client import MavClient, emulator_rig
from pymavlink.dialects.v20 import common as M

from antx_offboard.emulator import EmulatorConfig, EmulatorThread

LOITER = (4 << 16) | (3 << 24)
POSCTL = 3 << 16


@pytest.fixture
def rig(request):
    kw = getattr(request, "param", {})
    with emulator_rig(lockstep=kw.get("lockstep", True), seed=5, home=(45.5, 9.2, 120.0),
                      faults=tuple(kw.get("faults", ()))) as r:
        yield r


def _count_between(client, t0_ms, t1_ms):
    """Messages per type whose ATTITUDE-clock window is [t0, t1) (by arrival order)."""
    counts = {}
    inside = False
    for m in client.messages():
        if m.get_type() == "ATTITUDE":
            inside = t0_ms <= m.time_boot_ms < t1_ms
        if inside and m.get_srcComponent() == 1:
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    return counts


def test_default_stream_rates_on_both_links(rig):
    ctl, gcs, emu = rig
    ctl.wait_sim(3.2)
    c = _count_between(ctl.client, 1000, 3000)          # 2 simulated seconds
    expected = {"ATTITUDE": 100, "ATTITUDE_QUATERNION": 50, "HIGHRES_IMU": 50, "GLOBAL_POSITION_INT": 50,
                "LOCAL_POSITION_NED": 30, "ODOMETRY": 30, "SYS_STATUS": 5, "EXTENDED_SYS_STATE": 5,
                "HEARTBEAT": 1, "GPS_RAW_INT": 10, "ALTITUDE": 10, "VFR_HUD": 10, "SERVO_OUTPUT_RAW": 10,
                "ATTITUDE_TARGET": 10, "HOME_POSITION": 0.5, "BATTERY_STATUS": 0.5}
    for name, hz in expected.items():
        assert c.get(name, 0) == pytest.approx(2 * hz, abs=1), name
    # the GCS link runs PX4's normal-mode rates (ATTITUDE 15 Hz, SYS_STATUS 1 Hz)
    att = [m.time_boot_ms for m in gcs.messages("ATTITUDE") if 1000 <= m.time_boot_ms < 3000]
    assert len(att) == pytest.approx(30, abs=1)
    assert len([m for m in gcs.messages("SYS_STATUS")]) >= 3


@pytest.mark.parametrize("rig", [{"lockstep": False}], indirect=True)
def test_realtime_heartbeat_and_attitude_rates(rig):
    ctl, gcs, emu = rig
    ctl.client.wait_type("HEARTBEAT", timeout=3)
    since = ctl.client.mark()
    ctl.client.wait(lambda m: m.get_type() == "HEARTBEAT", timeout=3, since=since)
    ctl.client.wait(lambda m: m.get_type() == "HEARTBEAT", timeout=3, since=ctl.client.mark())
    att = ctl.client.messages("ATTITUDE", since)
    span = (att[-1].time_boot_ms - att[0].time_boot_ms) / 1000.0
    # counted on the vehicle's own clock (time_boot_ms); how closely simulated time follows
    # the wall clock (and the HEARTBEATs' wall spacing) is a machine property, measured by
    # bench/bench_realtime.py and bench/bench_timing_checks.py
    assert len(att) / span == pytest.approx(100, rel=0.05)


def test_set_message_interval_up_to_physics_rate(rig):
    ctl, gcs, emu = rig
    cl = ctl.client
    ctl.wait_sim(0.2)
    assert cl.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 4000).result == 0
    assert cl.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HIGHRES_IMU, 100).result == 0  # 10 kHz
    assert cl.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ODOMETRY, -1).result == 0      # off
    t0 = ctl.t
    ctl.wait_sim(t0 + 2.2)
    lp = [m for m in cl.messages("LOCAL_POSITION_NED") if t0 + 1 <= m.time_boot_ms / 1000 < t0 + 2]
    imu = [m for m in cl.messages("HIGHRES_IMU") if t0 + 1 <= m.time_usec / 1e6 < t0 + 2]
    assert len(lp) == pytest.approx(250, abs=1)
    assert len(imu) == pytest.approx(250, abs=1)          # clamped to the 250 Hz physics
    assert not [m for m in cl.messages("ODOMETRY") if m.time_usec / 1e6 > t0 + 0.5]
    since = cl.mark()
    ack = cl.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
    assert ack.result == 0
    mi = cl.wait_type("MESSAGE_INTERVAL", lambda m: m.message_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 3, since)
    assert mi.interval_us == 4000
    # the GCS link kept its own rates
    assert cl.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 0).result == 0
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 99999, 1000).result == 2     # unknown id: DENIED


def test_request_message_autopilot_version_home_ping_and_unknown(rig):
    ctl, gcs, emu = rig
    cl = ctl.client
    ctl.wait_sim(1.1)
    since = cl.mark()
    ack = cl.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == 0 and (ack.target_system, ack.target_component) == (1, 191)
    av = cl.wait_type("AUTOPILOT_VERSION", timeout=3, since=since)
    for bit in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT, M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
                M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED):
        assert av.capabilities & bit
    assert (av.flight_sw_version >> 24, (av.flight_sw_version >> 16) & 0xFF) == (1, 14)
    assert cl.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION).result == 0
    home = cl.wait_type("HOME_POSITION", timeout=3, since=since)
    assert (home.latitude, home.longitude, home.altitude) == (455000000, 92000000, 120000)
    gp = cl.wait_type("GLOBAL_POSITION_INT", timeout=3)
    assert gp.lat == pytest.approx(455000000, abs=20) and gp.lon == pytest.approx(92000000, abs=20)
    assert gp.alt == pytest.approx(120000, abs=60)
    assert cl.command(M.MAV_CMD_REQUEST_MESSAGE, 60000).result == 2                  # DENIED
    assert cl.command(M.MAV_CMD_DO_DIGICAM_CONTROL).result == 3                      # UNSUPPORTED
    # PING is echoed to the sender
    since = cl.mark()
    cl.send(M.MAVLink_ping_message(123456, 7, 0, 0))
    pong = cl.wait_type("PING", lambda m: m.seq == 7, 3, since)
    assert (pong.time_usec, pong.target_system, pong.target_component) == (123456, 1, 191)


def test_commands_for_other_targets_are_ignored(rig):
    ctl, gcs, emu = rig
    ctl.wait_sim(1.1)
    with pytest.raises(TimeoutError):
        gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=(2, 1), timeout=0.5)
    assert not emu.vehicle()["armed"]


def test_sys_status_health_and_landed_state_as_mavsdk_reads_them(rig):
    ctl, gcs, emu = rig
    cl = ctl.client
    early = cl.wait_type("SYS_STATUS", timeout=3)
    gps, gyro, accel, mag, prearm = 32, 1, 2, 4, 0x10000000
    assert early.onboard_control_sensors_present & gps
    assert not early.onboard_control_sensors_health & gps        # estimator initialising
    assert not early.onboard_control_sensors_health & prearm
    ctl.wait_sim(1.3)
    st = cl.wait_type("SYS_STATUS", timeout=3, since=cl.mark())
    for bit in (gps, gyro, accel, mag, prearm):
        assert st.onboard_control_sensors_present & bit and st.onboard_control_sensors_health & bit
    assert st.battery_remaining == 100 and st.voltage_battery > 14000
    es = cl.wait_type("EXTENDED_SYS_STATE", timeout=3)
    assert es.landed_state == M.MAV_LANDED_STATE_ON_GROUND


def test_parameters(rig):
    ctl, gcs, emu = rig
    since = gcs.mark()
    gcs.send(M.MAVLink_param_request_list_message(1, 1))
    first = gcs.wait_type("PARAM_VALUE", timeout=3, since=since)
    n = first.param_count
    gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == n - 1, 5, since)
    values = {m.param_id: m for m in gcs.messages("PARAM_VALUE", since)}
    for name in ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MPC_THR_HOVER", "MC_ROLLRATE_P", "MC_PITCHRATE_I",
                 "MC_YAWRATE_D", "MIS_TAKEOFF_ALT", "COM_DISARM_LAND", "COM_DISARM_PRFLT"):
        assert name in values, name
    assert values["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
    assert values["MIS_TAKEOFF_ALT"].param_value == pytest.approx(2.5)
    assert values["MC_ROLLRATE_P"].param_value == pytest.approx(0.15)
    # INT32 parameters go bytewise, as PX4 sends them
    obl = values["COM_OBL_RC_ACT"]
    assert obl.param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", obl.param_value))[0] == 0
    # PARAM_SET echoes the new value and takes effect
    since = gcs.mark()
    gcs.send(M.MAVLink_param_set_message(1, 1, b"MC_ROLLRATE_P", 0.2, M.MAV_PARAM_TYPE_REAL32))
    pv = gcs.wait_type("PARAM_VALUE", lambda m: m.param_id == "MC_ROLLRATE_P", 3, since)
    assert pv.param_value == pytest.approx(0.2)
    assert emu.call(lambda e: e.core.vehicle.params["MC_ROLLRATE_P"]) == pytest.approx(0.2)
    five = struct.unpack("<f", struct.pack("<i", 5))[0]
    gcs.send(M.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", five, M.MAV_PARAM_TYPE_INT32))
    gcs.wait_type("PARAM_VALUE", lambda m: m.param_id == "COM_OBL_RC_ACT", 3, since)
    assert emu.call(lambda e: e.core.vehicle.params["COM_OBL_RC_ACT"]) == 5


def test_garbage_truncated_and_bad_crc_are_counted_and_ignored(rig):
    ctl, gcs, emu = rig
    cl = ctl.client
    ctl.wait_sim(0.5)
    good = M.MAVLink_ping_message(1, 1, 0, 0).pack(M.MAVLink(None, 1, 191))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    for junk in (b"\x00\x01\x02garbage" * 20, good[:7], bytes(bad_crc), b"\xfd" * 300, b""):
        cl.send_raw(junk)
    since = cl.mark()
    cl.send(M.MAVLink_ping_message(99, 42, 0, 0))
    cl.wait_type("PING", lambda m: m.seq == 42, 3, since)      # still alive and answering
    st = emu.stats()["links"]["offboard"]
    assert st["rx_bad"] >= 4


def test_gcs_and_offboard_links_at_once_with_forwarding(rig):
    ctl, gcs, emu = rig
    ctl.wait_sim(1.2)
    gcs.wait_type("HEARTBEAT", lambda m: m.get_srcComponent() == 1, 3)
    ctl.client.wait_type("HEARTBEAT", lambda m: m.get_srcComponent() == 1, 3)
    # the daemon's STATUSTEXT reaches the ground station (forwarding), HEARTBEAT too
    since = gcs.mark()
    ctl.client.send(M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, b"antx: long_sweep SETTLE", 0, 0))
    ctl.client.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
    fwd = gcs.wait_type("STATUSTEXT", lambda m: m.text.startswith("antx:"), 3, since)
    assert (fwd.get_srcSystem(), fwd.get_srcComponent()) == (1, 191)
    gcs.wait_type("HEARTBEAT", lambda m: m.get_srcComponent() == 191, 3, since)
    # a mode change from the ground-station link takes effect for both
    assert gcs.set_mode(3).result == 0
    ctl.wait_until(lambda c: c.mode == POSCTL, 5)
    gcs.wait_type("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.custom_mode == POSCTL, 3)
    # setpoints addressed to the autopilot are not forwarded to the GCS
    assert not [m for m in gcs.messages("SET_ATTITUDE_TARGET")]
    st = emu.stats()
    assert st["links"]["offboard"]["peer"][1] == ctl.client.port
    assert st["links"]["gcs"]["forwarded"] >= 2


def test_peer_is_learned_from_incoming_packets():
    listener = MavClient(name="late")
    # both links send to free ports nobody listens on
    cfg = EmulatorConfig(offboard_port=free_udp_port(), gcs_port=free_udp_port(), bind_offboard_port=0,
                         bind_gcs_port=0)
    with EmulatorThread(cfg) as emu:
        listener.connect(emu.ports["offboard"])
        listener.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
        listener.wait_type("ATTITUDE", timeout=3)
    listener.close()


def test_setpoint_counters_and_latency(rig):
    ctl, gcs, emu = rig
    ctl.wait_sim(2.0)
    st = emu.stats()
    off = st["links"]["offboard"]
    assert off["setpoints"] >= 190 and off["setpoint_kinds"] == {"rates": off["setpoints"]}
    assert off["setpoints_per_sim_s"] == pytest.approx(100, rel=0.05)
    lat = off["latency_sim_s"]
    assert lat["n"] >= 190 and lat["max"] <= 0.0101       # answered within the frame (lockstep)
    assert off["latency_wall_s"]["n"] >= 190
    assert st["lockstep"]["frames"] >= 200 and st["lockstep"]["timeouts"] == 0
    # a setpoint for another system is not used
    before = off["setpoints_rejected"]
    ctl.client.send(M.MAVLink_set_attitude_target_message(0, 7, 1, 128, [1, 0, 0, 0], 0, 0, 0, 0.9))
    ctl.wait_sim(ctl.t + 0.1)
    assert emu.stats()["links"]["offboard"]["setpoints_rejected"] == before + 1


def test_runtime_link_faults(rig):
    ctl, gcs, emu = rig
    ctl.wait_sim(0.5)
    emu.add_fault("loss:100:gcs")                      # GCS link goes silent
    since = gcs.mark()
    ctl.wait_sim(ctl.t + 1.5)
    assert not [m for m in gcs.messages(since=since) if m.get_srcComponent() == 1][2:]
    emu.clear_faults()
    gcs.wait_type("ATTITUDE", timeout=3, since=gcs.mark())
    emu.add_fault("corrupt:50:gcs")
    ctl.wait_sim(ctl.t + 1.0)
    emu.clear_faults()
    assert emu.stats()["links"]["gcs"]["tx_messages"] > 0
    # delay in simulated time on the offboard link: setpoint latency grows by it
    emu.add_fault("delay:50")
    t0 = ctl.t
    ctl.wait_sim(t0 + 1.0)
    late = [m for m in ctl.client.messages("ATTITUDE") if m.time_boot_ms / 1000 > t0 + 0.5]
    assert late
    lat = emu.stats()["links"]["offboard"]["latency_sim_s"]
    assert lat["max"] >= 0.05 - 1e-9             # telemetry reaches the controller 50 ms late
    emu.clear_faults()
    assert emu.stats()["lockstep"]["timeouts"] == 0   # delayed frames still lock-step


@pytest.mark.parametrize("rig", [{"faults": ("drop:1.0:0.5", "battery_sag:0.5:95", "mode_switch:2.0:POSCTL")}],
                         indirect=True)
def test_timed_faults_drop_sag_and_mode_switch(rig):
    ctl, gcs, emu = rig
    ctl.wait_sim(2.5, timeout=20)
    att = [m.time_boot_ms for m in ctl.client.messages("ATTITUDE")]
    assert not [t for t in att if 1000 <= t < 1500]           # link silent for 0.5 s
    assert [t for t in att if t >= 1500]
    bat = [m for m in ctl.client.messages("SYS_STATUS")]
    assert bat[-1].battery_remaining <= 5
    texts = [m.text for m in gcs.messages("STATUSTEXT")]
    assert any("battery" in t.lower() for t in texts)
    ctl.wait_until(lambda c: c.mode == POSCTL, 5)
    assert emu.vehicle()["user_mode"] == "POSCTL"
    # battery critical: arming refused
    assert gcs.arm().result == 1


@pytest.mark.parametrize("vehicle", ["antx", "sih_quadx"])
def test_every_parameter_the_daemon_reads_is_served(vehicle):
    # PX4 has each of them (v1.14: CA_ROTORn_PZ defaults to 0); a name the emulator lacks cost
    # every flight two 0.5 s PARAM_REQUEST_READ time-outs before OFFBOARD (CA_ROTORn_PZ did)
    from antx_offboard.emulator.server import build_core
    from antx_offboard.runtime.daemon import _PARAMS_READ

    params = build_core(EmulatorConfig(vehicle=vehicle), epoch_us=0).vehicle.params
    assert [n for n in _PARAMS_READ if params.get(n) is None] == []
    assert [params.get(f"CA_ROTOR{i}_PZ").value for i in range(4)] == [0.0] * 4
