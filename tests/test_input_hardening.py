"""Input hardening of the daemon's link and the emulator's reader, driven by hypothesis.

Invariants, for the codec's datagram and stream decoding and the emulator's inbound parse:
nothing raises; every message passed on has finite, in-bound state fields (the bounds of
link/messages.py, restated here by hand); the counters account for every frame
(``received == accepted + unknown_id + other_sysid + duplicate + out_of_order + bad_value +
time_backwards``, and a datagram of whole frames is received frame for frame); valid frames
inside garbage are still found. Frames are made by pymavlink's own packer (``msg.pack``), the
independent other side. The bench's coverage-guided target is bench/fuzz_link.py.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from antx_offboard.emulator.core import EmulatorCore
from antx_offboard.link import messages as M
from antx_offboard.link.codec import Codec, frame_datagram

SETTINGS = settings(max_examples=200, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# the bounds as the physical reasoning gives them (link/messages.py's docstring), by hand
ANGLE = 2 * math.pi
RATE = 4000 * math.pi / 180
POS = 1e5
VEL = 200.0

REASONS = ("accepted", "unknown_id", "other_sysid", "duplicate", "out_of_order", "bad_value",
           "time_backwards")


def _pack(msg: mavlink.MAVLink_message, seq: int, sysid: int = 1, compid: int = 1) -> bytes:
    mav = mavlink.MAVLink(None, sysid, compid)
    mav.seq = seq & 0xFF
    return msg.pack(mav)


def _account(c: Codec) -> None:
    s = c.stats
    assert s.received == sum(getattr(s, r) for r in REASONS), s


def _in_bounds(msg: M.Message) -> None:
    if isinstance(msg, M.Attitude):
        assert all(abs(v) <= ANGLE for v in (msg.roll_rad, msg.pitch_rad, msg.yaw_rad))
        assert all(abs(v) <= RATE for v in (msg.p_rad_s, msg.q_rad_s, msg.r_rad_s))
    elif isinstance(msg, M.LocalPosition):
        assert all(abs(v) <= POS for v in (msg.x_m, msg.y_m, msg.z_m))
        assert all(abs(v) <= VEL for v in (msg.vx_m_s, msg.vy_m_s, msg.vz_m_s))
    elif isinstance(msg, M.ActuatorOutputs):
        assert all(math.isfinite(v) for v in msg.outputs)
    for name in getattr(type(msg), "__slots__", ()):
        v = getattr(msg, name)
        if isinstance(v, float) and name not in ("value", "wire_value"):   # PARAM_VALUE: any float
            assert math.isfinite(v), (name, msg)


# --- strategies ---------------------------------------------------------------------------------

WILD = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                 st.sampled_from([math.nan, math.inf, -math.inf, 1e30, -1e30, 7.0, 100.0, 1e6]),
                 st.floats(-3.0, 3.0, width=32))


@st.composite
def telemetry(draw: st.DrawFn) -> mavlink.MAVLink_message:
    """A state message with any field values (finite, NaN, Inf, huge)."""
    kind = draw(st.sampled_from(("att", "pos", "aos", "hb", "ack")))
    t = draw(st.integers(0, 2**32 - 1))
    if kind == "att":
        return mavlink.MAVLink_attitude_message(t, *(draw(WILD) for _ in range(6)))
    if kind == "pos":
        return mavlink.MAVLink_local_position_ned_message(t, *(draw(WILD) for _ in range(6)))
    if kind == "aos":
        return mavlink.MAVLink_actuator_output_status_message(
            t * 1000, draw(st.integers(0, 32)), [draw(WILD) for _ in range(32)])
    if kind == "hb":
        return mavlink.MAVLink_heartbeat_message(2, 12, 129, draw(st.integers(0, 2**32 - 1)), 4, 3)
    return mavlink.MAVLink_command_ack_message(176, 0, 0, 0, 1, 191)


@st.composite
def frames(draw: st.DrawFn) -> list[bytes]:
    """Whole frames from the vehicle (and sometimes others), sequence numbers in order, with
    duplicates and reordering drawn in."""
    n = draw(st.integers(1, 8))
    seq0 = draw(st.integers(0, 255))
    out = []
    for k in range(n):
        sysid = draw(st.sampled_from((1, 1, 1, 255, 42)))
        out.append(_pack(draw(telemetry()), seq0 + k, sysid))
    if draw(st.booleans()):            # a duplicate
        j = draw(st.integers(0, n - 1))
        out.insert(j + 1, out[j])
    if n > 1 and draw(st.booleans()):  # a swap
        j = draw(st.integers(0, len(out) - 2))
        out[j], out[j + 1] = out[j + 1], out[j]
    return out


@st.composite
def mutated(draw: st.DrawFn) -> bytes:
    """A datagram of valid frames with random damage: truncation, bit flips, CRC breaks,
    garbage around and between."""
    parts = draw(frames())
    data = bytearray(b"".join(parts))
    for _ in range(draw(st.integers(0, 4))):
        op = draw(st.sampled_from(("flip", "cut", "crc", "insert")))
        if not data:
            break
        i = draw(st.integers(0, len(data) - 1))
        if op == "flip":
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "cut":
            del data[i:]
        elif op == "crc":
            data[i] ^= 0xFF
        else:
            data[i:i] = draw(st.binary(max_size=40))
    return bytes(data)


# --- the daemon's codec -------------------------------------------------------------------------

@SETTINGS
@given(st.binary(max_size=600))
def test_arbitrary_bytes_never_raise_nor_pass(data: bytes) -> None:
    c = Codec()
    msgs = c.decode(data, 0, datagram=True) + Codec().decode(data, 0)
    for m in msgs:
        _in_bounds(m)
    _account(c)


@SETTINGS
@given(frames())
def test_whole_frames_are_accounted_for_frame_by_frame(parts: list[bytes]) -> None:
    c = Codec()
    msgs = c.decode(b"".join(parts), 5, datagram=True)
    s = c.stats
    assert (s.received, s.bad_crc, s.bad_data) == (len(parts), 0, 0)
    assert s.accepted == len(msgs)
    _account(c)
    for m in msgs:
        _in_bounds(m)
        # from another system only what is addressed to our component (here: COMMAND_ACK)
        assert m.sysid == 1 or (m.target_system, m.target_component) == (1, 191)
    # the same frames one per datagram: the same verdicts
    c2 = Codec()
    msgs2 = [m for p in parts for m in c2.decode(p, 5, datagram=True)]
    assert msgs2 == msgs and c2.stats == s


@SETTINGS
@given(mutated())
def test_damaged_datagrams_never_raise_and_pass_only_clean_messages(data: bytes) -> None:
    for datagram in (True, False):
        c = Codec()
        for m in c.decode(data, 0, datagram=datagram):
            _in_bounds(m)
        _account(c)


@SETTINGS
@given(st.binary(max_size=300), st.binary(max_size=300), st.integers(0, 255),
       st.floats(-3, 3), st.integers(1, 2**31))
def test_a_valid_frame_inside_garbage_is_found(head: bytes, tail: bytes, seq: int, roll: float,
                                               t_ms: int) -> None:
    frame = _pack(mavlink.MAVLink_attitude_message(t_ms, roll, 0.0, 0.0, 0.0, 0.0, 0.0), seq)
    spans, *_ = frame_datagram(head + frame + tail)
    assert (len(head), len(frame)) in spans
    c = Codec()
    msgs = [m for m in c.decode(head + frame + tail, 0, datagram=True) if isinstance(m, M.Attitude)]
    assert any(m.raw == frame for m in msgs)
    _account(c)


@SETTINGS
@given(st.lists(st.tuples(st.sampled_from(("att", "pos")), WILD), min_size=1, max_size=20))
def test_bad_values_are_counted_and_never_passed(items: list[tuple[str, float]]) -> None:
    c = Codec()
    bad = 0
    for k, (kind, v) in enumerate(items):
        if kind == "att":
            msg = mavlink.MAVLink_attitude_message(k, v, 0.0, 0.0, 0.0, 0.0, v)
            ok = abs(v) <= ANGLE and abs(v) <= RATE          # NaN fails both
        else:
            msg = mavlink.MAVLink_local_position_ned_message(k, v, 0.0, 0.0, v, 0.0, 0.0)
            ok = abs(v) <= VEL
        bad += not ok
        out = c.decode(_pack(msg, k), 0, datagram=True)
        assert len(out) == ok
    assert c.stats.bad_value == bad
    _account(c)


# --- examples of each reason (numbers by hand) ------------------------------------------------

def test_each_reason_has_its_own_counter() -> None:
    att = [_pack(mavlink.MAVLink_attitude_message(t, 0.1, 0, 0, 0, 0, 0), s)
           for s, t in ((0, 1000), (1, 1010), (2, 1005), (3, 1020))]
    gcs = _pack(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), 9, 255, 190)
    nan = _pack(mavlink.MAVLink_attitude_message(1030, math.nan, 0, 0, 0, 0, 0), 4)
    c = Codec()
    seen = []
    for d in (att[0], att[1], att[1], att[0], gcs, att[2], att[3], nan):
        seen += [m.time_boot_s for m in c.decode(d, 0, datagram=True)]
    # 1.005 s after 1.010 s with the next sequence number: the clock went back
    assert seen == [1.0, 1.01, 1.02]
    s = c.stats
    assert (s.duplicate, s.out_of_order, s.other_sysid, s.time_backwards, s.bad_value) == (
        1, 1, 1, 1, 1)
    assert (s.received, s.accepted) == (8, 3)


def test_a_gcs_request_addressed_to_us_still_passes() -> None:
    req = _pack(mavlink.MAVLink_param_request_list_message(1, 191), 0, 255, 190)
    other = _pack(mavlink.MAVLink_param_request_list_message(1, 1), 1, 255, 190)
    c = Codec(1, 191, 1, 1)
    assert [m.name for m in c.decode(req + other, 0, datagram=True)] == ["PARAM_REQUEST_LIST"]
    assert c.stats.other_sysid == 1


def test_a_restart_after_silence_passes_and_a_jump_back_without_one_does_not() -> None:
    def att(t_ms: int, seq: int) -> bytes:
        return _pack(mavlink.MAVLink_attitude_message(t_ms, 0, 0, 0, 0, 0, 0), seq)

    hb = _pack(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3), 0)
    c = Codec()
    assert len(c.decode(att(12_000, 100), 0, datagram=True)) == 1
    # 0.5 s later (monotonic receive time), back to 0.5 s after boot: not a reboot
    assert c.decode(att(500, 101), 500_000_000, datagram=True) == []
    assert c.stats.time_backwards == 1
    # 2 s of silence, then a fresh HEARTBEAT and boot time near 0 (sequence from 0): a reboot;
    # the service's restart check then sees time_boot go 12.0 -> 0.6 s
    t = 2_500_000_000
    out = c.decode(hb + att(600, 1), t, datagram=True)
    assert [type(m).__name__ for m in out] == ["Heartbeat", "Attitude"]
    assert out[1].time_boot_s == 0.6 and c.stats.time_backwards == 1


# --- the emulator's reader ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def core() -> EmulatorCore:
    from antx_offboard.emulator import EmulatorConfig, build_core

    c = build_core(EmulatorConfig(seed=1), ("127.0.0.1", 9), ("127.0.0.1", 9))
    c.start()
    return c


@settings(max_examples=200, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.one_of(st.binary(max_size=400), mutated()))
def test_the_emulator_takes_any_datagram(core: EmulatorCore, data: bytes) -> None:
    link = core.links["offboard"]
    before = link.stats.rx_datagrams
    core.receive("offboard", data, ("127.0.0.1", 9))
    core.step()
    core.drain()
    s = link.stats
    assert s.rx_datagrams == before + 1
    assert s.rx_bad == s.rx_bad_crc + s.rx_bad_data
    v = core.vehicle.truth
    assert all(math.isfinite(x) for x in (v.x_m, v.y_m, v.z_m, v.roll_rad, v.pitch_rad, v.yaw_rad))


# --- the reply address of udpin -----------------------------------------------------------------

class _StubTransport:
    is_datagram = True
    endpoint = "udpin://stub"

    def __init__(self) -> None:
        self.confirmed = 0

    def confirm_peer(self) -> None:
        self.confirmed += 1


def test_only_a_valid_vehicle_frame_confirms_the_reply_address() -> None:
    from antx_offboard.link.vehicle_link import VehicleLink

    tr = _StubTransport()
    link = VehicleLink(tr, Codec(1, 191, 1, 1))          # type: ignore[arg-type]
    att = mavlink.MAVLink_attitude_message(5, 0, 0, 0, 0, 0, 0)
    for data in (b"\xfd\x09garbage", _pack(att, 0, 42, 1),
                 _pack(mavlink.MAVLink_attitude_message(6, math.nan, 0, 0, 0, 0, 0), 1)):
        link._on_bytes(data, 0)
    assert tr.confirmed == 0        # garbage, another system, a NaN state: the address stays
    link._on_bytes(_pack(att, 2), 0)
    assert tr.confirmed == 1
