"""Codec: encode/decode against pymavlink's generated codec as the independent other side.

Expected numbers are hand-checked (custom_mode bit layout, unit scalings, quaternions of simple
rotations, bytewise integer parameters), not copied from the codec's output.
"""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from antx_offboard.link import messages as M
from antx_offboard.link.codec import Codec, fields_of, message_id
from antx_offboard.vocab import MavSeverity, Px4Mode, do_set_mode_params


def vehicle(sysid: int = 1, compid: int = 1) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, sysid, compid)
    mav.robust_parsing = True
    return mav


def frame(mav: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> bytes:
    buf = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return buf


def parse_one(data: bytes) -> mavlink.MAVLink_message:
    msgs = vehicle(9, 9).parse_buffer(data)
    assert msgs is not None and len(msgs) == 1
    return msgs[0]


# --- decoding -----------------------------------------------------------------------------------

def test_heartbeat_decodes_with_px4_mode_properties() -> None:
    v = vehicle()
    data = frame(v, v.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                       129, 50593792, mavlink.MAV_STATE_ACTIVE))
    (hb,) = Codec().decode(data, rx_time_ns=42)
    assert isinstance(hb, M.Heartbeat)
    assert (hb.sysid, hb.compid, hb.seq, hb.rx_time_ns) == (1, 1, 0, 42)
    assert (hb.type, hb.autopilot, hb.custom_mode) == (2, 12, 50593792)
    assert hb.armed and hb.custom_mode_enabled
    assert (hb.main_mode, hb.sub_mode, hb.mode_name) == (4, 3, "AUTO.LOITER")
    assert hb.raw == data  # the frame exactly as received, for the flight log


def test_telemetry_units() -> None:
    v = vehicle()
    data = (
        frame(v, v.attitude_encode(12345, 0.1, -0.2, 3.0, 0.4, -0.5, 0.6))
        + frame(v, v.local_position_ned_encode(2000, 1.0, 2.0, -3.0, 0.5, -0.25, 0.125))
        + frame(v, v.sys_status_encode(7, 7, 5, 250, 15800, 1234, 76, 10, 0, 0, 0, 0, 0))
        + frame(v, v.extended_sys_state_encode(0, mavlink.MAV_LANDED_STATE_IN_AIR))
        + frame(v, v.home_position_encode(473977418, 85455939, 488000, 0.5, -0.5, 0.1,
                                          [1, 0, 0, 0], 0, 0, 0, 99))
    )
    att, pos, sys, ext, home = Codec().decode(data, rx_time_ns=7)
    assert isinstance(att, M.Attitude)
    assert att.time_boot_s == pytest.approx(12.345)
    assert (att.roll_rad, att.pitch_rad, att.yaw_rad) == pytest.approx((0.1, -0.2, 3.0))
    assert (att.p_rad_s, att.q_rad_s, att.r_rad_s) == pytest.approx((0.4, -0.5, 0.6))
    assert isinstance(pos, M.LocalPosition)
    assert pos.time_boot_s == 2.0
    assert (pos.x_m, pos.y_m, pos.z_m, pos.vx_m_s, pos.vy_m_s, pos.vz_m_s) == (
        1.0, 2.0, -3.0, 0.5, -0.25, 0.125)
    assert isinstance(sys, M.SysStatus)
    assert sys.battery_pct == 76.0
    assert sys.voltage_v == pytest.approx(15.8)  # mV -> V
    assert sys.current_a == pytest.approx(12.34)  # cA -> A
    assert sys.load_pct == pytest.approx(25.0)  # d% -> %
    assert sys.drop_rate_comm_pct == pytest.approx(0.1)  # c% -> %
    assert sys.unhealthy_sensors == 2 and sys.sensor_healthy(1) is True
    assert sys.sensor_healthy(2) is False and sys.sensor_healthy(8) is None
    assert isinstance(ext, M.ExtendedSysState) and ext.in_air and not ext.on_ground
    assert ext.landed_state_name == "IN_AIR"
    assert isinstance(home, M.HomePosition)
    assert home.latitude_deg == pytest.approx(47.3977418)
    assert home.altitude_m == pytest.approx(488.0)
    assert home.time_usec == 99


def test_unknown_values_are_none_not_sentinels() -> None:
    v = vehicle()
    data = frame(v, v.sys_status_encode(0, 0, 0, 0, 0xFFFF, -1, -1, 0, 0, 0, 0, 0, 0))
    data += frame(v, v.battery_status_encode(
        0, 0, 0, 0x7FFF, [16000, 4000] + [0xFFFF] * 8, -1, -1, -1, -1))
    sys, bat = Codec().decode(data, 0)
    assert (sys.battery_pct, sys.voltage_v, sys.current_a) == (None, None, None)
    assert isinstance(bat, M.BatteryStatus)
    assert bat.temperature_c is None and bat.current_a is None and bat.remaining_pct is None
    assert bat.cell_voltages_v == pytest.approx((16.0, 4.0))
    assert bat.voltage_v == pytest.approx(20.0)


def test_attitude_quaternion_euler() -> None:
    v = vehicle()
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)  # 90 deg yaw
    (aq,) = Codec().decode(frame(v, v.attitude_quaternion_encode(1, c, 0, 0, s, 0, 0, 0.3)), 0)
    assert isinstance(aq, M.AttitudeQuaternion)
    assert aq.euler_rad == pytest.approx((0.0, 0.0, math.pi / 2), abs=1e-6)
    assert aq.r_rad_s == pytest.approx(0.3)


def test_command_ack_and_autopilot_version() -> None:
    v = vehicle()
    data = frame(v, v.command_ack_encode(176, mavlink.MAV_RESULT_IN_PROGRESS, 40, 0, 1, 191))
    data += frame(v, v.autopilot_version_encode(0xE4EF, 0x010E03FF, 0, 0, 0, [0] * 8, [0] * 8,
                                                [0] * 8, 0x26AC, 0x11, 42))
    ack, ver = Codec().decode(data, 0)
    assert isinstance(ack, M.CommandAck)
    assert (ack.command, ack.progress, ack.target_system, ack.target_component) == (176, 40, 1, 191)
    assert ack.in_progress and not ack.accepted and ack.result_name == "IN_PROGRESS"
    assert isinstance(ver, M.AutopilotVersion)
    assert ver.flight_sw_version_str == "1.14.3"  # 0x01 0x0E 0x03, type 0xFF = release


def test_param_value_px4_bytewise_integers() -> None:
    v = vehicle()
    as_float = struct.unpack("<f", struct.pack("<i", 5))[0]  # 5 packed bytewise: 7.0e-45
    data = frame(v, v.param_value_encode(b"MPC_THR_HOVER", 0.5, mavlink.MAV_PARAM_TYPE_REAL32,
                                         1000, 17))
    data += frame(v, v.param_value_encode(b"COM_OF_LOSS_T", 1.0, mavlink.MAV_PARAM_TYPE_REAL32,
                                          1000, 18))
    data += frame(v, v.param_value_encode(b"NAV_DLL_ACT", as_float, mavlink.MAV_PARAM_TYPE_INT32,
                                          1000, 19))
    hover, loss, dll = Codec().decode(data, 0)
    assert isinstance(hover, M.ParamValue)
    assert (hover.name, hover.value, hover.count, hover.index) == ("MPC_THR_HOVER", 0.5, 1000, 17)
    assert loss.value == 1.0
    assert dll.value == 5 and isinstance(dll.value, int)
    # an ArduPilot-style (C-cast) decoder would take the float as it is
    (cast,) = Codec(param_bytewise=False).decode(data[len(data) // 3 * 2:], 0)
    assert cast.value == pytest.approx(as_float)


def test_actuator_output_status_keeps_the_first_active_outputs() -> None:
    # PX4 fills `active` with actuator_outputs.noutputs (a count): 4 motors -> 4 values
    v = vehicle()
    vals = [0.25, 0.5, 0.75, 1.0] + [9.0] * 28
    data = frame(v, v.actuator_output_status_encode(123456789, 4, vals))
    (a,) = Codec().decode(data, 7)
    assert isinstance(a, M.ActuatorOutputs)
    assert (a.time_usec, a.active, a.outputs, a.rx_time_ns) == (123456789, 4, (0.25, 0.5, 0.75, 1.0), 7)
    (z,) = Codec().decode(frame(v, v.actuator_output_status_encode(1, 0, [0.0] * 32)), 8)
    assert isinstance(z, M.ActuatorOutputs) and z.outputs == ()


def test_untyped_known_ids_come_as_raw_and_unknown_ids_are_counted() -> None:
    v = vehicle()
    gps = frame(v, v.gps_raw_int_encode(1, 3, 1, 2, 3, 4, 5, 6, 7, 8))
    c = Codec()
    (raw,) = c.decode(gps, 5)
    assert isinstance(raw, M.RawMessage)
    assert (raw.id, raw.name, raw.known, raw.raw) == (24, "GPS_RAW_INT", True, gps)
    assert fields_of(raw.raw)["satellites_visible"] == 8
    # Hand-made MAVLink 2 frame with an id the dialect does not define (0x00BEEF = 48879).
    unknown = bytes([0xFD, 2, 0, 0, 77, 3, 4, 0xEF, 0xBE, 0x00, 0xAA, 0xBB, 0x12, 0x34])
    # Its CRC cannot be checked: counted, never passed on (stream and datagram framing alike)
    assert c.decode(unknown, 6) == []
    assert c.decode(unknown, 7, datagram=True) == []
    s = c.stats
    assert (s.unknown_id, s.received, s.accepted, s.bad_data) == (2, 3, 1, 0)


# --- link quality counters ----------------------------------------------------------------------

def test_bad_crc_is_counted_and_parsing_recovers() -> None:
    v = vehicle()
    good1 = frame(v, v.attitude_encode(1, 0, 0, 0, 0, 0, 0))
    bad = bytearray(frame(v, v.attitude_encode(2, 0.5, 0, 0, 0, 0, 0)))
    bad[12] ^= 0xFF  # flip a payload byte: CRC no longer matches
    good2 = frame(v, v.attitude_encode(3, 0, 0, 0, 0, 0, 0))
    c = Codec()
    msgs = c.decode(good1 + bytes(bad) + good2, 0)
    assert [m.time_boot_s for m in msgs] == [0.001, 0.003]
    s = c.stats
    assert (s.bad_crc, s.received) == (1, 2)
    assert s.dropped == 1  # the corrupted frame's sequence number never arrived intact


def test_garbage_is_bad_data() -> None:
    v = vehicle()
    c = Codec()
    msgs = c.decode(b"\x00\x01hello" + frame(v, v.heartbeat_encode(2, 12, 0, 0, 3)), 0)
    assert len(msgs) == 1 and isinstance(msgs[0], M.Heartbeat)
    assert c.stats.bad_data == 1 and c.stats.bad_crc == 0


def test_truncated_datagram_does_not_eat_the_next_one() -> None:
    v = vehicle()
    first = frame(v, v.attitude_encode(1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6))
    second = frame(v, v.attitude_encode(2, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6))
    assert len(first) == 10 + 28 + 2  # no zero bytes to trim: header + full payload + CRC
    c = Codec()
    assert c.decode(first[:15], 0, datagram=True) == []
    assert [m.time_boot_s for m in c.decode(second, 0, datagram=True)] == [0.002]
    assert c.stats.bad_data == 1
    # On a stream (TCP/serial) the same split is just a frame arriving in two reads.
    s = Codec()
    assert s.decode(first[:15], 0) == [] and len(s.decode(first[15:], 0)) == 1
    assert s.stats.bad_data == 0


def _seq_frames(seqs: list[int], sysid: int = 1, compid: int = 1) -> list[bytes]:
    v = vehicle(sysid, compid)
    out = []
    for s in seqs:
        v.seq = s
        out.append(v.attitude_encode(s, 0, 0, 0, 0, 0, 0).pack(v))
    return out


@pytest.mark.parametrize(
    "seqs, dropped, out_of_order, duplicate",
    [
        ([0, 1, 2, 3], 0, 0, 0),
        ([0, 1, 4, 5], 2, 0, 0),  # 2 and 3 lost
        ([253, 254, 255, 0, 1], 0, 0, 0),  # wraps at 255
        ([254, 1], 2, 0, 0),  # 255 and 0 lost across the wrap
        ([0, 2, 1, 3], 0, 1, 0),  # 1 late: first counted dropped, then out of order
        ([0, 1, 1, 2], 0, 0, 1),
        ([10, 11, 5], 0, 1, 0),  # far behind: out of order, never negative drops
    ],
)
def test_sequence_gaps(seqs: list[int], dropped: int, out_of_order: int, duplicate: int) -> None:
    c = Codec()
    for f in _seq_frames(seqs):
        c.decode(f, 0)
    s = c.stats
    assert (s.dropped, s.out_of_order, s.duplicate, s.received) == (
        dropped, out_of_order, duplicate, len(seqs))


def test_sequences_are_tracked_per_sender() -> None:
    a = _seq_frames([0, 1, 2], sysid=1, compid=1)
    b = _seq_frames([100, 101], sysid=255, compid=190)  # a GCS interleaved with the vehicle
    c = Codec()
    for f in (a[0], b[0], a[1], b[1], a[2]):
        c.decode(f, 0)
    assert c.stats.dropped == 0


# --- encoding -----------------------------------------------------------------------------------

def test_rates_setpoint_encoding() -> None:
    c = Codec(1, 191, 1, 1)
    m = parse_one(c.encode_rates_target(123456, 0.1, -0.2, 0.3, 0.41))
    assert m.get_type() == "SET_ATTITUDE_TARGET"
    assert (m.get_srcSystem(), m.get_srcComponent()) == (1, 191)
    assert (m.target_system, m.target_component) == (1, 1)
    assert m.type_mask == 128  # ATTITUDE_IGNORE: PX4 takes body rates + thrust
    assert m.time_boot_ms == 123456
    assert (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust) == pytest.approx(
        (0.1, -0.2, 0.3, 0.41))
    # time_boot_ms is a uint32: wraps rather than failing to pack
    assert parse_one(c.encode_rates_target(2**32 + 5, 0, 0, 0, 0)).time_boot_ms == 5


def test_attitude_setpoint_encoding() -> None:
    m = parse_one(Codec().encode_attitude_target(10, 0.0, 0.0, math.pi / 2, 0.5))
    assert m.type_mask == 7  # all three body rates ignored, attitude + thrust used
    s = math.sqrt(0.5)
    assert m.q == pytest.approx([s, 0.0, 0.0, s], abs=1e-7)  # 90 deg yaw
    assert m.thrust == 0.5
    m = parse_one(Codec().encode_attitude_target(10, math.pi / 2, 0.0, 0.0, 0.5))
    assert m.q == pytest.approx([s, s, 0.0, 0.0], abs=1e-7)  # 90 deg roll
    with pytest.raises(ValueError, match="unit quaternion"):
        Codec().encode_attitude_target_q(0, [1, 1, 0, 0], 0.5)


def test_actuator_control_target_encoding() -> None:
    m = parse_one(Codec().encode_actuator_control_target(987654321, 0.1, -0.2, 0.05, 0.42))
    assert m.get_type() == "SET_ACTUATOR_CONTROL_TARGET"
    assert (m.group_mlx, m.time_usec, m.target_system, m.target_component) == (0, 987654321, 1, 1)
    assert m.controls == pytest.approx([0.1, -0.2, 0.05, 0.42, 0, 0, 0, 0])


def test_velocity_setpoint_encoding() -> None:
    m = parse_one(Codec().encode_velocity_target(5, 1.0, -0.5, 0.2, yaw_rad=0.3))
    assert m.coordinate_frame == 1  # MAV_FRAME_LOCAL_NED
    # position (1+2+4) and acceleration (64+128+256) ignored, yaw used, yaw rate (2048) ignored
    assert m.type_mask == 1 + 2 + 4 + 64 + 128 + 256 + 2048 == 2503
    assert (m.vx, m.vy, m.vz, m.yaw) == pytest.approx((1.0, -0.5, 0.2, 0.3))
    m = parse_one(Codec().encode_velocity_target(5, 0, 0, 0, yaw_rate_rad_s=0.1))
    assert m.type_mask == 455 + 1024
    assert m.yaw_rate == pytest.approx(0.1)


@pytest.mark.parametrize(
    "call",
    [
        lambda c: c.encode_rates_target(0, math.nan, 0, 0, 0.5),
        lambda c: c.encode_rates_target(0, 0, math.inf, 0, 0.5),
        lambda c: c.encode_rates_target(0, 0, 0, 0, 1.5),
        lambda c: c.encode_rates_target(0, 0, 0, 0, -0.1),
        lambda c: c.encode_actuator_control_target(0, 1.2, 0, 0, 0.5),
        lambda c: c.encode_actuator_control_target(0, 0, 0, 0, math.nan),
        lambda c: c.encode_velocity_target(0, math.nan, 0, 0),
        lambda c: c.encode_command_long(176, [0] * 8),
        lambda c: c.encode_param_request_read("A_NAME_LONGER_THAN_16"),
    ],
)
def test_encoders_reject_bad_numbers(call) -> None:  # type: ignore[no-untyped-def]
    c = Codec()
    with pytest.raises(ValueError):
        call(c)
    assert c.stats.sent == 0 and c.seq == 0  # nothing was half-sent


def test_heartbeat_and_command_encoding() -> None:
    c = Codec()
    hb = parse_one(c.encode_heartbeat())
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode) == (18, 8, 0, 0)
    assert (hb.get_srcSystem(), hb.get_srcComponent(), hb.get_seq()) == (1, 191, 0)
    main_, sub = do_set_mode_params(Px4Mode.AUTO_LOITER)[1:]
    cmd = parse_one(c.encode_command_long(176, [1, main_, sub], confirmation=2))
    assert (cmd.command, cmd.confirmation, cmd.get_seq()) == (176, 2, 1)
    assert (cmd.param1, cmd.param2, cmd.param3, cmd.param7) == (1.0, 4.0, 3.0, 0.0)
    p = parse_one(c.encode_param_request_read("MPC_THR_HOVER"))
    assert (p.param_id, p.param_index, p.target_system, p.target_component) == (
        "MPC_THR_HOVER", -1, 1, 1)
    assert c.stats.sent == 3 and c.seq == 3


def test_sequence_number_wraps() -> None:
    c = Codec()
    seqs = [parse_one(c.encode_heartbeat()).get_seq() for _ in range(258)]
    assert seqs[:2] == [0, 1] and seqs[255:] == [255, 0, 1]


# --- STATUSTEXT chunking ------------------------------------------------------------------------

def test_short_statustext_is_one_frame_with_id_zero() -> None:
    frames = Codec().encode_statustext("Experiment long_sweep: EXCITE", MavSeverity.NOTICE)
    assert len(frames) == 1
    m = parse_one(frames[0])
    assert (m.text, m.severity, m.id, m.chunk_seq) == ("Experiment long_sweep: EXCITE", 5, 0, 0)
    exactly_50 = "x" * 50
    assert len(Codec().encode_statustext(exactly_50)) == 1


def test_long_statustext_is_chunked_and_reassembled() -> None:
    text = "".join(f"{i:02d}abcdefgh" for i in range(12))  # 120 characters
    tx = Codec()
    frames = tx.encode_statustext(text, MavSeverity.WARNING)
    parsed = [parse_one(f) for f in frames]
    assert [len(p.text) for p in parsed] == [50, 50, 20]
    assert [p.chunk_seq for p in parsed] == [0, 1, 2]
    assert len({p.id for p in parsed}) == 1 and parsed[0].id != 0
    assert "".join(p.text for p in parsed) == text
    msgs = Codec().decode(b"".join(frames), 0)
    assert [m.complete for m in msgs] == [False, False, True]
    assert msgs[-1].text == text and msgs[-1].severity == MavSeverity.WARNING
    # the next long text gets a new id
    assert parse_one(tx.encode_statustext(text)[0]).id == parsed[0].id + 1


def test_statustext_filling_its_last_chunk_gets_a_terminating_empty_chunk() -> None:
    text = "y" * 100
    frames = Codec().encode_statustext(text)
    assert [len(parse_one(f).text) for f in frames] == [50, 50, 0]
    msgs = Codec().decode(b"".join(frames), 0)
    assert msgs[-1].complete and msgs[-1].text == text


def test_statustext_utf8_character_across_chunks_survives_reassembly() -> None:
    text = "a" + "é" * 40  # 81 bytes; byte 50 falls inside an 'é'
    frames = Codec().encode_statustext(text)
    assert [len(parse_one(f)._text_raw.rstrip(b"\0")) for f in frames] == [50, 31]
    msgs = Codec().decode(b"".join(frames), 0)
    assert msgs[-1].complete and msgs[-1].text == text


def test_message_ids_by_name() -> None:
    assert message_id("ATTITUDE") == 30
    assert message_id("local_position_ned") == 32
    assert message_id("MAVLINK_MSG_ID_HIGHRES_IMU") == 105
    assert message_id(331) == 331
    with pytest.raises(ValueError):
        message_id("NOT_A_MESSAGE")


# --------------------------------------------------------------------------- the receive fast path


def _datagram(rng, with_others: bool) -> bytes:
    """A datagram as PX4/the emulator sends it: several MAVLink 2 frames back to back, values
    with zeros at the end of the payload (MAVLink 2 trims them) and NaN/huge floats."""
    from pymavlink.dialects.v20 import common as mav

    tx = mav.MAVLink(None, 1, 1)
    tx.seq = int(rng.integers(0, 256))

    def f():
        return float(rng.choice([0.0, -0.0, 1e30, float("nan"), float(rng.normal())]))

    msgs = [
        mav.MAVLink_attitude_message(int(rng.integers(0, 2**32)), f(), f(), f(), f(), f(), 0.0),
        mav.MAVLink_local_position_ned_message(int(rng.integers(0, 2**32)), f(), f(), f(), f(), 0.0, 0.0),
        mav.MAVLink_actuator_output_status_message(int(rng.integers(0, 2**63)), int(rng.integers(0, 40)),
                                                  [f() for _ in range(4)] + [0.0] * 28),
    ]
    if with_others:
        msgs.insert(int(rng.integers(0, 4)), mav.MAVLink_heartbeat_message(2, 12, 0x9D, 6 << 16, 4, 3))
    rng.shuffle(msgs)
    return b"".join(m.pack(tx) for m in msgs)


def _same(a, b) -> bool:
    import math as _m

    if type(a) is not type(b) or a.raw != b.raw:
        return False
    for k in a.__slots__:
        x, y = getattr(a, k), getattr(b, k)
        if isinstance(x, float) and _m.isnan(x) and isinstance(y, float) and _m.isnan(y):
            continue
        if isinstance(x, tuple):
            if len(x) != len(y) or any(not (p == q or (p != p and q != q)) for p, q in zip(x, y)):
                return False
            continue
        if x != y:
            return False
    return True


def test_the_datagram_fast_path_decodes_as_pymavlinks_parser():
    """ATTITUDE, LOCAL_POSITION_NED and ACTUATOR_OUTPUT_STATUS taken from their bytes give the
    same messages, raw bytes and counters as pymavlink's robust parser; anything that is not
    a clean datagram (garbage, a bad CRC, a cut frame) goes the parser's way, counted as before."""
    import numpy as np

    rng = np.random.default_rng(11)
    fast, slow = Codec(), Codec()
    for k in range(400):
        d = _datagram(rng, with_others=k % 3 == 0)
        if k % 10 == 7:       # garbage in front, a flipped CRC byte, a cut frame
            d = [b"\x00\x55" + d, d[:-1] + bytes([d[-1] ^ 0xFF]), d[:-5]][k % 3]
        a = fast.decode(d, k, datagram=True)
        b = slow.decode(d, k)
        if k % 10 == 7 and k % 3 == 2:
            slow._reset_parser()          # the stream parser keeps a cut frame; a datagram does not
        assert len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b)), k
    fs, ss = fast.stats, slow.stats
    assert (fs.received, fs.bad_crc, fs.dropped, fs.duplicate) == (ss.received, ss.bad_crc, ss.dropped, ss.duplicate)
    assert fs.received > 1100 and fs.bad_crc > 0


def test_rates_setpoint_fast_path_is_byte_for_byte_pymavlinks_frame() -> None:
    """The unsigned rate setpoint is framed by the codec itself (framing.pack_v2): every byte,
    the sequence number's wrap and the trailing-zero trimming as pymavlink's own pack."""
    import random

    rng = random.Random(15)
    c = Codec(sysid=255, compid=190, target_sysid=1, target_compid=1)
    ref = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    for i in range(300):          # 300 frames: the sequence number wraps once
        t = rng.choice([0, 1, rng.randrange(2**32)])
        p, q, r = (rng.choice([0.0, -0.0, rng.uniform(-8, 8)]) for _ in range(3))
        thrust = rng.choice([0.0, 1.0, rng.random()])
        ours = c.encode_rates_target(t, p, q, r, thrust)
        theirs = ref.set_attitude_target_encode(t, 1, 1, 128, [1.0, 0.0, 0.0, 0.0], p, q, r,
                                                thrust).pack(ref)
        ref.seq = (ref.seq + 1) & 0xFF
        assert ours == theirs, i
