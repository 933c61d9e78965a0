"""The emulator's setpoint fast path (core._FastRx) reads what pymavlink reads.

Unsigned MAVLink 2 SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED and
SET_ACTUATOR_CONTROL_TARGET are decoded with the generated classes' own ``struct`` instead of
pymavlink's parser. Here pymavlink (the reference codec) decodes the same frames: the fields
must be the same values, and a core that takes every frame through pymavlink must end in the
same state (counters, setpoint, forwarded bytes) as one that takes the fast path.
"""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M

from antx_offboard.emulator import core as core_mod
from antx_offboard.emulator.server import EmulatorConfig, build_core, datagrams
from antx_offboard.link.framing import pack_v2

CLASSES = (M.MAVLink_set_attitude_target_message, M.MAVLink_set_position_target_local_ned_message,
           M.MAVLink_set_actuator_control_target_message)
_FMT_VALUES = {"B": st.integers(0, 255), "H": st.integers(0, 65535), "I": st.integers(0, 2**32 - 1),
               "Q": st.integers(0, 2**64 - 1),
               "f": st.floats(width=32, allow_nan=True, allow_infinity=True)}


def _codes(cls) -> list[str]:
    """The struct codes of the class's wire fields, one per value (arrays expanded)."""
    fmt = cls.unpacker.format.lstrip("<")
    out, n = [], ""
    for c in fmt:
        if c.isdigit():
            n += c
        else:
            out += [c] * int(n or 1)
            n = ""
    return out


def _same(a, b) -> bool:
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return type(a) is type(b) and a == b


def _pymavlink(frame: bytes):
    mav = M.MAVLink(None, 0, 0)
    mav.robust_parsing = True
    msgs = mav.parse_buffer(frame)
    assert msgs and len(msgs) == 1
    return msgs[0]


@st.composite
def _frames(draw):
    cls = draw(st.sampled_from(CLASSES))
    values = [draw(_FMT_VALUES[c]) for c in _codes(cls)]
    payload = cls.unpacker.pack(*values)
    seq, sysid, compid = draw(st.integers(0, 255)), draw(st.integers(1, 255)), draw(st.integers(0, 255))
    # pack_v2 trims trailing zero bytes (MAVLink 2): short payloads are zero-padded on decode
    return cls, pack_v2(cls.id, cls.crc_extra, payload, seq, sysid, compid)


@settings(max_examples=300, deadline=None)
@given(_frames())
def test_fast_decode_is_pymavlinks(case):
    cls, frame = case
    junk = b"\x00\x13"
    data = junk + frame + junk             # the frame at an offset inside a datagram
    got = core_mod._FAST_RX[cls.id].decode(data, len(junk), len(frame))
    want = _pymavlink(frame)
    for name in cls.fieldnames:
        assert _same(getattr(got, name), getattr(want, name)), name
    for getter in ("get_msgId", "get_type", "get_srcSystem", "get_srcComponent", "get_seq", "get_signed"):
        assert getattr(got, getter)() == getattr(want, getter)(), getter
    assert bytes(got.get_msgbuf()) == bytes(want.get_msgbuf()) == frame


def test_only_whole_unsigned_v2_frames_take_the_fast_path():
    with pytest.raises(ValueError, match="char"):
        core_mod._FastRx(M.MAVLink_statustext_message)
    assert set(core_mod._FAST_RX) == {cls.id for cls in CLASSES}


def _setpoint_stream(rng: random.Random) -> list[bytes]:
    """Datagrams of setpoints of every kind, some addressed to everyone (forwarded), some to
    another vehicle (refused), with repeated and skipped sequence numbers, one with two frames."""
    out = []
    sat, spt, act = CLASSES
    for k in range(300):
        seq = k if k % 50 else max(0, k - 3)           # now and then a sequence going back
        target = (1, 1) if k % 7 else ((0, 0) if k % 2 else (2, 1))
        kind = k % 3
        if kind == 0:
            tm = rng.choice((0, 7, 64, 128, 128 | 64, 135))
            q = [rng.uniform(-1, 1) for _ in range(4)]
            if k % 40 == 0:
                q = [float("nan")] * 4
            pay = sat.unpacker.pack(k * 4, *q, rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-2, 2),
                                    rng.uniform(-0.2, 1.2), target[0], target[1], tm)
            frame = pack_v2(sat.id, sat.crc_extra, pay, seq, 1, 191)
        elif kind == 1:
            frame_id = rng.choice((M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, 3))
            vals = [rng.uniform(-5, 5) for _ in range(11)]
            pay = spt.unpacker.pack(k * 4, *vals, rng.choice((0, 0b110111000, 0b110000111, 0xFFF)),
                                    target[0], target[1], frame_id)
            frame = pack_v2(spt.id, spt.crc_extra, pay, seq, 1, 191)
        else:
            ctrl = [rng.uniform(-1.5, 1.5) for _ in range(8)]
            pay = act.unpacker.pack(k * 4000, *ctrl, rng.choice((0, 0, 1)), target[0], target[1])
            frame = pack_v2(act.id, act.crc_extra, pay, seq, 1, 191)
        if k % 25 == 0 and out:
            out[-1] += frame                              # two frames in one datagram
        else:
            out.append(frame)
    return out


@pytest.mark.parametrize("vehicle", ["antx", "sih_quadx"])
def test_a_core_on_the_fast_path_ends_as_one_on_pymavlink(monkeypatch, vehicle):
    stream = _setpoint_stream(random.Random(5))

    def run(fast: bool):
        monkeypatch.setattr(core_mod, "_FAST_RX", core_mod._FAST_RX if fast else {})
        core = build_core(EmulatorConfig(vehicle=vehicle, seed=3), ("127.0.0.1", 1), ("127.0.0.1", 2))
        core.start(0)
        wire = []
        sps = []
        for i, data in enumerate(stream):
            core.receive("offboard", data, ("127.0.0.1", 9), i)
            core.step(i)
            sps.append(core.vehicle.sp)
            wire += datagrams(core.drain())
        links = {n: lk.stats.as_dict(1.0, core.vehicle.t_s) for n, lk in core.links.items()}
        return wire, sps, links, core.offboard_setpoints, core.vehicle.snapshot()

    fast, slow = run(True), run(False)
    assert fast[2]["offboard"]["setpoints"] > 50 and fast[2]["gcs"]["forwarded"] > 5
    assert fast[2]["offboard"]["setpoints_rejected"] > 5
    assert fast[2]["offboard"]["rx_out_of_order"] > 0 or fast[2]["offboard"]["rx_duplicate"] > 0
    assert fast == slow


@settings(max_examples=400, deadline=None)
@given(st.integers(0, 299), st.lists(st.tuples(st.integers(0, 80), st.integers(0, 255)), max_size=3),
       st.integers(-3, 3), st.binary(max_size=4))
def test_one_valid_frame_is_what_frame_datagram_finds(k, flips, cut, tail):
    # core._one_valid_frame skips link.codec.frame_datagram for one whole valid frame: whenever
    # it says so, frame_datagram (the reference walk) must find exactly that frame, nothing else
    from antx_offboard.link.codec import frame_datagram

    stream = _setpoint_stream(random.Random(k))
    b = bytearray(stream[k % len(stream)])
    for i, x in flips:
        if i < len(b):
            b[i] = x
    if cut < 0:
        del b[cut:]
    elif cut > 0:
        b += tail
    data = bytes(b)
    if core_mod._one_valid_frame(data):
        assert frame_datagram(data) == ([(0, len(data))], 0, 0, 0)
    elif not flips and cut == 0 and len(frame_datagram(data)[0]) == 1 and not any(frame_datagram(data)[1:]):
        raise AssertionError("a whole valid frame missed the fast path")
