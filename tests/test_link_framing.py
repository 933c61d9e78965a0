"""link/framing.py against pymavlink itself: the packer byte for byte, the walker frame for frame.

References are pymavlink's own ``msg.pack(mav)`` and its robust parser (``parse_buffer`` with
``robust_parsing = True``), never framing.py's output.
"""

from __future__ import annotations

import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from antx_offboard.emulator import EmulatorConfig, build_core
from antx_offboard.emulator import core as emulator_core
from antx_offboard.emulator.streams import BUILDERS
from antx_offboard.link import framing

# --------------------------------------------------------------------------- random messages

_INT_RANGES = {
    "uint8_t": (0, 2**8 - 1), "int8_t": (-2**7, 2**7 - 1), "uint16_t": (0, 2**16 - 1),
    "int16_t": (-2**15, 2**15 - 1), "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1),
    "uint64_t": (0, 2**64 - 1), "int64_t": (-2**63, 2**63 - 1),
}
_CLASSES = sorted(M.mavlink_map.values(), key=lambda c: c.id)


def _value(ftype: str, n: int) -> st.SearchStrategy:
    if ftype == "char":
        return st.binary(max_size=n)
    if ftype in ("float", "double"):
        one = st.floats(width=32 if ftype == "float" else 64, allow_nan=False)
    else:
        one = st.integers(*_INT_RANGES[ftype])
    return st.lists(one, min_size=n, max_size=n) if n else one


@st.composite
def messages(draw, classes=_CLASSES):
    """A generated pymavlink message with random field values (constructor order = fieldnames)."""
    cls = draw(st.sampled_from(classes))
    length = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    args = [draw(_value(t, length[name])) for name, t in zip(cls.fieldnames, cls.fieldtypes)]
    return cls(*args)


ids = st.integers(0, 255)


def _pymavlink_pack(msg, seq: int, sysid: int, compid: int, signed: bool = False,
                    v1: bool = False) -> bytes:
    mav = M.MAVLink(None, sysid, compid)
    mav.seq = seq
    if signed:
        mav.signing.secret_key = bytes(range(32))
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 3
        mav.signing.timestamp = 1234567
    return msg.pack(mav, force_mavlink1=v1)


# --------------------------------------------------------------------------- packer


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msg=messages(), seq=ids, sysid=ids, compid=ids)
def test_encode_is_pymavlinks_pack_for_any_message_of_the_dialect(msg, seq, sysid, compid):
    assert framing.encode(msg, seq, sysid, compid) == _pymavlink_pack(msg, seq, sysid, compid)


def test_pack_v2_trims_trailing_zeros_but_keeps_one_byte():
    hb = M.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0)
    ref = _pymavlink_pack(hb, 9, 1, 1)
    assert ref[1] == 1                                    # pymavlink keeps one payload byte
    assert framing.pack_v2(0, hb.crc_extra, bytes(9), 9, 1, 1) == ref


def test_every_message_the_emulator_sends_is_packed_as_pymavlink_packs_it(monkeypatch):
    """Drive a core through streams, commands, parameters, ping, timesync and status texts;
    every message it frames is checked against pymavlink's pack with the same seq and ids."""
    seen: dict[str, int] = {}
    real = framing.encode

    def checked(msg, seq, sysid, compid):
        out = real(msg, seq, sysid, compid)
        assert out == _pymavlink_pack(msg, seq, sysid, compid), msg.get_type()
        seen[msg.get_type()] = seen.get(msg.get_type(), 0) + 1
        return out

    real_pack = emulator_core.pack_v2

    def checked_payload(msgid, extra, payload, seq, sysid, compid):
        # the high-rate streams framed from their payloads (emulator.streams.PAYLOADS): the
        # frame pymavlink decodes must pack back to the same bytes
        out = real_pack(msgid, extra, payload, seq, sysid, compid)
        msg = M.MAVLink(None, 0, 0).parse_char(out)
        assert msg is not None and msg.get_msgId() == msgid, msgid
        assert out == _pymavlink_pack(msg, seq, sysid, compid), msg.get_type()
        seen[msg.get_type()] = seen.get(msg.get_type(), 0) + 1
        return out

    monkeypatch.setattr(emulator_core, "encode", checked)
    monkeypatch.setattr(emulator_core, "pack_v2", checked_payload)
    core = build_core(EmulatorConfig(seed=3))
    gcs = M.MAVLink(None, 255, 190)
    addr = ("127.0.0.1", 14550)

    def send(msg):
        core.receive("offboard", msg.pack(gcs), addr)
        gcs.seq = (gcs.seq + 1) % 256

    def command(cmd, *p):
        send(M.MAVLink_command_long_message(1, 1, cmd, 0, *(list(p) + [0.0] * (7 - len(p)))))

    core.start()
    for name in BUILDERS:           # every stream the emulator can send, at 50 Hz
        command(M.MAV_CMD_SET_MESSAGE_INTERVAL, getattr(M, f"MAVLINK_MSG_ID_{name}"), 20000)
    command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE)
    send(M.MAVLink_param_request_list_message(1, 1))
    send(M.MAVLink_ping_message(5, 7, 0, 0))
    send(M.MAVLink_timesync_message(0, 42))
    for _ in range(250 * 2):        # past the estimator's start-up
        core.step()
    command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    command(M.MAV_CMD_NAV_TAKEOFF, *([float("nan")] * 6), 2.5)
    for _ in range(250 * 2):
        core.step()
    expected = set(BUILDERS) | {"COMMAND_ACK", "PARAM_VALUE", "PING", "TIMESYNC", "MESSAGE_INTERVAL",
                                "STATUSTEXT"}
    expected -= {n for n in BUILDERS if BUILDERS[n](core.vehicle, core.geo) is None}
    assert expected <= set(seen), expected - set(seen)
    assert sum(seen.values()) > 256                       # the sequence number wrapped


def test_emulator_datagrams_parse_cleanly_in_pymavlink():
    core = build_core(EmulatorConfig(seed=1))
    core.start()
    for _ in range(250):
        core.step()
    rx = M.MAVLink(None, 0, 0)
    n = 0
    for _link, data, _addr, _solo in core.drain():
        msgs = rx.parse_buffer(data) or []
        assert [m.get_type() for m in msgs if m.get_type() == "BAD_DATA"] == []
        n += len(msgs)
    assert n > 100


# --------------------------------------------------------------------------- walker


def _pymavlink_frames(stream: bytes) -> list[tuple]:
    rx = M.MAVLink(None, 0, 0)
    rx.robust_parsing = True
    out = []
    for m in rx.parse_buffer(stream) or []:
        if m.get_type() == "BAD_DATA":
            continue
        buf = bytes(m.get_msgbuf())
        if m.get_type().startswith("UNKNOWN_"):
            out.append((None, buf))
        else:
            out.append(((m.get_msgId(), m.get_srcSystem(), m.get_srcComponent(), m.get_seq()), buf))
    return out


def _walker_frames(stream: bytes) -> list[tuple]:
    out = []
    for f in framing.iter_frames(stream):
        if f.ok is False:
            continue
        buf = stream[f.offset:f.offset + f.length]
        out.append((None if f.ok is None else (f.msgid, f.sysid, f.compid, f.seq), buf))
    return out


_V1_CLASSES = [c for c in _CLASSES if c.id < 256]


@st.composite
def frames(draw):
    """(bytes, msgid) of one frame pymavlink packed: MAVLink 1, 2, or 2 signed."""
    kind = draw(st.sampled_from(("v1", "v2", "signed")))
    msg = draw(messages(_V1_CLASSES if kind == "v1" else _CLASSES))
    data = _pymavlink_pack(msg, draw(ids), draw(ids), draw(ids), signed=kind == "signed",
                           v1=kind == "v1")
    return data, type(msg).id


garbage = st.one_of(
    st.binary(max_size=40),                                      # may hold 0xFD / 0xFE
    st.binary(max_size=40).map(lambda b: bytes(x for x in b if x not in (0xFD, 0xFE))),
    st.just(b"\xfd"), st.just(b"\xfe\x05"),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(parts=st.lists(st.tuples(garbage, frames()), max_size=8), tail=garbage,
       cut=st.integers(0, 30))
def test_walker_frames_a_garbled_stream_as_pymavlink_does(parts, tail, cut):
    stream = b"".join(g + f for g, (f, _mid) in parts) + tail
    stream = stream[:len(stream) - cut] if cut < len(stream) else stream     # truncation
    assert _walker_frames(stream) == _pymavlink_frames(stream)


@settings(max_examples=100, deadline=None)
@given(parts=st.lists(st.tuples(frames(), st.binary(max_size=20).map(
    lambda b: bytes(x for x in b if x not in (0xFD, 0xFE)))), min_size=1, max_size=6))
def test_walker_finds_every_frame_between_clean_garbage(parts):
    stream = b"".join(f + g for (f, _mid), g in parts)
    got = [f for f in framing.iter_frames(stream)]
    assert [f.msgid for f in got] == [mid for (_f, mid), _g in parts]
    assert all(f.ok for f in got)
    for f, ((data, _mid), _g) in zip(got, parts):
        assert stream[f.offset:f.offset + f.length] == data
        rx = M.MAVLink(None, 0, 0)
        (m,) = rx.parse_buffer(data)
        assert f.payload == bytes(m.get_payload() if f.version == 1 else data[10:10 + data[1]])
        assert f.signed == (f.version == 2 and bool(data[2] & 1))


def test_walker_flags_a_bad_crc_and_keeps_framing():
    att = M.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    good = _pymavlink_pack(att, 1, 1, 1)
    bad = bytearray(good)
    bad[12] ^= 0x40                                              # a payload bit
    fs = list(framing.iter_frames(bytes(bad) + good))
    assert [(f.msgid, f.ok) for f in fs] == [(30, False), (30, True)]
    assert [(f.msgid, f.ok) for f in framing.iter_frames(bytes(bad), check=False)] == [(30, None)]


def test_walker_stops_at_a_truncated_frame_and_reads_v1_headers():
    v1 = _pymavlink_pack(M.MAVLink_attitude_message(1, 0, 0, 0, 0, 0, 0), 7, 42, 200, v1=True)
    fs = list(framing.iter_frames(b"\x00\x01" + v1 + v1[:-1]))
    assert [(f.version, f.msgid, f.sysid, f.compid, f.seq, f.offset, f.length) for f in fs] == [
        (1, 30, 42, 200, 7, 2, len(v1))]
    assert struct.unpack("<I", fs[0].payload[:4]) == (1,)
    assert framing.first_frame(b"") is None
    assert framing.first_frame(v1[:5]) is None
    assert framing.first_frame(b"junk" + v1).msgid == 30


@pytest.mark.parametrize("stx", [0xFD, 0xFE])
def test_walker_reports_unknown_message_ids_without_a_verdict(stx):
    if stx == 0xFD:
        frame = bytes([0xFD, 1, 0, 0, 5, 1, 1, 0xFF, 0xFF, 0x00, 9, 0, 0])     # msgid 65535
    else:
        frame = bytes([0xFE, 1, 5, 1, 1, 255, 9, 0, 0])                       # msgid 255
    fs = list(framing.iter_frames(frame))
    assert len(fs) == 1 and fs[0].length == len(frame)
    assert fs[0].msgid not in M.mavlink_map and fs[0].ok is None
    assert _walker_frames(frame) == _pymavlink_frames(frame)
