"""VehicleLink against a minimal fake vehicle over real UDP sockets on 127.0.0.1 (free ports).

The fake vehicle is written here with pymavlink's generated codec only (not the project's
emulator). Every wait is ``asyncio.wait_for`` on a condition; the only timers are the fake
vehicle's own delayed replies and the link's request time-outs under test.
"""

from __future__ import annotations

import asyncio
import functools
import math
import os
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from antx_offboard.errors import LinkError
from antx_offboard.link import (
    Attitude,
    CommandAck,
    CommandRejected,
    Heartbeat,
    LinkTimeout,
    LocalPosition,
    ParamValue,
    RawMessage,
    StatusText,
    VehicleLink,
    setpoint_values,
)
from antx_offboard.vocab import MavCmd, MavResult, Px4Mode, do_set_mode_params

OFFBOARD = 6 << 16  # 393216
AUTO_LOITER = 4 << 16 | 3 << 24  # 50593792


def arun(fn: Callable[..., Awaitable[Any]]) -> Callable[..., Any]:
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        return asyncio.run(asyncio.wait_for(fn(*args, **kwargs), 10.0))
    return wrapper


class FakeVehicle(asyncio.DatagramProtocol):
    """PX4-ish sysid 1 / compid 1 on 127.0.0.1:<free port>, speaking through pymavlink's codec.

    ``on_command[cmd_id](msg) -> list of (delay_s, result, progress)`` decides the ACKs.
    """

    def __init__(self, sysid: int = 1, compid: int = 1) -> None:
        self.mav = mavlink.MAVLink(None, sysid, compid)
        self.mav.robust_parsing = True
        self.rx: list[Any] = []
        self.event = asyncio.Event()
        self.peer: Any = None
        self.tr: asyncio.DatagramTransport | None = None
        self.on_command: dict[int, Callable[[Any], list[tuple[float, int, int]]]] = {}
        self.params: dict[str, tuple[float, int]] = {"MPC_THR_HOVER": (0.5, 9)}
        self.ignore_param_requests = 0

    @classmethod
    async def start(cls, **kw: Any) -> FakeVehicle:
        v = cls(**kw)
        loop = asyncio.get_running_loop()
        v.tr, _ = await loop.create_datagram_endpoint(lambda: v, local_addr=("127.0.0.1", 0))
        return v

    @property
    def port(self) -> int:
        assert self.tr is not None
        return int(self.tr.get_extra_info("sockname")[1])

    def close(self) -> None:
        if self.tr is not None:
            self.tr.close()

    # --- sending ---
    def frame(self, msg: Any) -> bytes:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def send_bytes(self, data: bytes, to: Any = None) -> None:
        assert self.tr is not None
        self.tr.sendto(data, to or self.peer)

    def send(self, msg: Any, to: Any = None) -> None:
        self.send_bytes(self.frame(msg), to)

    def heartbeat(self, custom_mode: int = AUTO_LOITER, armed: bool = True) -> Any:
        return self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                         1 | (128 if armed else 0), custom_mode,
                                         mavlink.MAV_STATE_ACTIVE)

    def ack(self, cmd: int, result: int, progress: int = 0, to_sys: int = 1,
            to_comp: int = 191) -> Any:
        return self.mav.command_ack_encode(cmd, result, progress, 0, to_sys, to_comp)

    # --- receiving ---
    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.peer = addr
        for m in self.mav.parse_buffer(data) or []:
            if m.get_msgId() < 0:
                continue
            self.rx.append(m)
            if m.get_type() == "COMMAND_LONG" and m.command in self.on_command:
                loop = asyncio.get_running_loop()
                for delay, result, progress in self.on_command[m.command](m):
                    a = self.ack(m.command, result, progress, m.get_srcSystem(),
                                 m.get_srcComponent())
                    if delay <= 0:
                        self.send(a)
                    else:
                        loop.call_later(delay, self.send, a)
            elif m.get_type() == "PARAM_REQUEST_READ":
                if self.ignore_param_requests > 0:
                    self.ignore_param_requests -= 1
                elif m.param_id in self.params:
                    value, ptype = self.params[m.param_id]
                    self.send(self.mav.param_value_encode(m.param_id.encode(), value, ptype,
                                                          len(self.params), 0))
        self.event.set()

    def received(self, type_name: str) -> list[Any]:
        return [m for m in self.rx if m.get_type() == type_name]

    async def until(self, cond: Callable[[], bool], timeout: float = 2.0) -> None:
        async def loop() -> None:
            while not cond():
                self.event.clear()
                await self.event.wait()
        await asyncio.wait_for(loop(), timeout)


@dataclass
class Pair:
    link: VehicleLink
    vehicle: FakeVehicle


async def connect(mode: str = "udpin", **kw: Any) -> Pair:
    """udpin: the link binds a free port, the vehicle sends first (PX4 SITL -> 14540) and the
    link learns its peer from that heartbeat. udpout: the vehicle binds, the link sends to it."""
    v = await FakeVehicle.start()
    if mode == "udpin":
        link = await VehicleLink.open("udpin://127.0.0.1:0", **kw)
        v.peer = ("127.0.0.1", link.local_address[1])
        with link.messages(Heartbeat) as first:  # subscribed before the vehicle sends
            v.send(v.heartbeat())
            await first.get(2.0)
    else:
        link = await VehicleLink.open(f"udpout:127.0.0.1:{v.port}", **kw)
    return Pair(link, v)


async def handshake(p: Pair) -> Heartbeat:
    """One more vehicle heartbeat, received."""
    with p.link.messages(Heartbeat) as hbs:
        p.vehicle.send(p.vehicle.heartbeat())
        return await hbs.get(2.0)


# --- heartbeat, telemetry, hooks ------------------------------------------------------------------

@arun
async def test_wait_heartbeat_ignores_other_systems_and_caches_latest() -> None:
    p = await connect()
    try:
        v, link = p.vehicle, p.link
        wait = asyncio.ensure_future(link.wait_heartbeat(2.0))
        await asyncio.sleep(0)  # start the waiter task (it subscribes on its first step)
        gcs = mavlink.MAVLink(None, 255, 190)  # a ground station heartbeat first: not the vehicle
        v.send_bytes(gcs.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                          0, 0, 0).pack(gcs))
        v.send(v.heartbeat(custom_mode=OFFBOARD))
        hb = await wait
        assert (hb.sysid, hb.compid, hb.custom_mode, hb.mode_name) == (1, 1, 393216, "OFFBOARD")
        assert hb.armed and hb.is_offboard
        cached = link.latest(Heartbeat)
        assert cached is not None and cached.sysid == 1  # the GCS did not overwrite it
    finally:
        p.link.close()
        p.vehicle.close()


@arun
async def test_wait_heartbeat_times_out() -> None:
    link = await VehicleLink.open("udpin://127.0.0.1:0")
    try:
        t0 = time.monotonic()
        with pytest.raises(LinkTimeout, match=r"no HEARTBEAT from sysid 1 compid 1 within 0.2 s"):
            await link.wait_heartbeat(0.2)
        assert time.monotonic() - t0 >= 0.2  # never gives up early (how late: a machine matter)
    finally:
        link.close()


@arun
async def test_telemetry_streams_callbacks_hooks_and_rx_times() -> None:
    rx_raw: list[tuple[bytes, int]] = []
    tx_raw: list[tuple[bytes, int]] = []
    p = await connect(rx_hook=lambda d, t: rx_raw.append((d, t)),
                      tx_hook=lambda d, t: tx_raw.append((d, t)))
    link, v = p.link, p.vehicle
    try:
        await handshake(p)
        seen: list[Any] = []
        sub = link.on_message(seen.append, Attitude, LocalPosition)
        stream = link.messages(Attitude)
        t_before = time.monotonic_ns()
        att = v.frame(v.mav.attitude_encode(1500, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03))
        pos = v.frame(v.mav.local_position_ned_encode(1500, 1, 2, -3, 0.1, 0.2, -0.3))
        gps = v.frame(v.mav.gps_raw_int_encode(1, 3, 1, 2, 3, 4, 5, 6, 7, 8))
        v.send_bytes(att + pos + gps)  # three frames in one datagram
        a = await stream.get(2.0)
        assert isinstance(a, Attitude) and a.roll_rad == pytest.approx(0.1)
        assert a.time_boot_s == pytest.approx(1.5)
        assert t_before <= a.rx_time_ns <= time.monotonic_ns()
        assert a.raw == att
        assert [type(m) for m in seen] == [Attitude, LocalPosition]
        assert seen[1].rx_time_ns == a.rx_time_ns  # same datagram, same receive time
        assert link.latest(LocalPosition).z_m == -3.0  # type: ignore[union-attr]
        raw = link.latest_raw("GPS_RAW_INT")
        assert isinstance(raw, RawMessage) and raw.raw == gps
        assert rx_raw[-1] == (att + pos + gps, a.rx_time_ns)  # the datagram as it arrived
        sub.cancel()
        stream.close()
        link.send_rates(0.1, 0.2, 0.3, 0.4, time_boot_ms=777)
        await v.until(lambda: bool(v.received("SET_ATTITUDE_TARGET")))
        sat = v.received("SET_ATTITUDE_TARGET")[0]
        assert sat.type_mask == 128 and sat.time_boot_ms == 777
        assert sat.thrust == pytest.approx(0.4)
        assert tx_raw[-1][0] == sat.get_msgbuf()
        s = link.stats
        assert s.received >= 4 and s.sent == 1 and s.bytes_tx == len(tx_raw[-1][0])
    finally:
        link.close()
        v.close()


@arun
async def test_callback_errors_are_counted_and_do_not_stop_others() -> None:
    p = await connect()
    link, v = p.link, p.vehicle
    try:
        await handshake(p)

        def broken(msg: Any) -> None:
            raise RuntimeError("subscriber bug")

        link.on_message(broken, Attitude)
        good = link.messages(Attitude)
        v.send(v.mav.attitude_encode(1, 0, 0, 0, 0, 0, 0))
        assert isinstance(await good.get(2.0), Attitude)
        assert link.stats.callback_errors == 1
        assert "subscriber bug" in link.stats.last_error
    finally:
        link.close()
        v.close()


@arun
async def test_stream_overflow_keeps_newest() -> None:
    p = await connect()
    link, v = p.link, p.vehicle
    try:
        await handshake(p)
        small = link.messages(Attitude, maxsize=2)
        marker = link.messages(LocalPosition)
        v.send_bytes(b"".join(v.frame(v.mav.attitude_encode(i, 0, 0, 0, 0, 0, 0))
                              for i in (1, 2, 3, 4)))
        v.send(v.mav.local_position_ned_encode(0, 0, 0, 0, 0, 0, 0))
        await marker.get(2.0)
        assert [small.get_nowait().time_boot_s for _ in range(2)] == [0.003, 0.004]
        assert small.overflows == 2 and link.stats.queue_overflows == 2
    finally:
        link.close()
        v.close()


@arun
async def test_close_ends_iteration_and_pending_waits() -> None:
    p = await connect()
    link, v = p.link, p.vehicle
    try:
        await handshake(p)
        got: list[Any] = []
        first = asyncio.Event()
        stream = link.messages(Attitude)

        async def consume() -> None:
            async for msg in stream:
                got.append(msg)
                first.set()

        task = asyncio.ensure_future(consume())
        pending = asyncio.ensure_future(link.wait_heartbeat(5.0))
        v.send(v.mav.attitude_encode(1, 0, 0, 0, 0, 0, 0))
        await asyncio.wait_for(first.wait(), 2)
        link.close()
        await asyncio.wait_for(task, 2)  # async for ended
        with pytest.raises(LinkError, match="link closed"):
            await asyncio.wait_for(pending, 2)
        assert await link.wait_closed() is None
        with pytest.raises(LinkError):
            link.messages(Attitude)
    finally:
        link.close()
        v.close()


# --- COMMAND_LONG / COMMAND_ACK -------------------------------------------------------------------

@arun
async def test_command_ack_matching_ignores_other_commands_senders_and_addressees() -> None:
    p = await connect()
    link, v = p.link, p.vehicle
    try:
        await handshake(p)
        other = mavlink.MAVLink(None, 2, 1)  # another vehicle on the same link

        def reply(m: Any) -> list[tuple[float, int, int]]:
            v.send(v.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, MavResult.ACCEPTED))  # different command
            v.send(v.ack(mavlink.MAV_CMD_DO_SET_MODE, MavResult.DENIED, to_sys=1, to_comp=99))  # for another component
            v.send_bytes(other.command_ack_encode(mavlink.MAV_CMD_DO_SET_MODE, 4, 0, 0, 1, 191).pack(other))  # sysid 2
            return [(0.0, MavResult.ACCEPTED, 0)]

        v.on_command[mavlink.MAV_CMD_DO_SET_MODE] = reply
        ack = await link.set_mode(Px4Mode.AUTO_LOITER, timeout_s=1.0)
        assert isinstance(ack, CommandAck) and ack.accepted
        assert (ack.command, ack.sysid, ack.target_system, ack.target_component) == (
            176, 1, 1, 191)
        (cmd,) = v.received("COMMAND_LONG")
        assert (cmd.param1, cmd.param2, cmd.param3, cmd.confirmation) == (1.0, 4.0, 3.0, 0)
        assert (cmd.target_system, cmd.target_component) == (1, 1)
        assert (cmd.get_srcSystem(), cmd.get_srcComponent()) == (1, 191)
    finally:
        link.close()
        v.close()


@arun
async def test_command_retried_with_confirmation_when_first_is_lost() -> None:
    p = await connect()
    link, v = p.link, p.vehicle
    try:
        await handshake(p)
        # the first COMMAND_LONG is "lost": no ACK for confirmation 0
        v.on_command[mavlink.MAV_CMD_DO_SET_MODE] = lambda m: [] if m.confirmation == 0 else [(0.0, 0, 0)]
        ack = await link.command_long(MavCmd.DO_SET_MODE, do_set_mode_params(OFFBOARD),
                                      timeout_s=0.15, retries=3)
        assert ack.accepted
        assert [m.confirmation for m in v.received("COMMAND_LONG")] == [0, 1]
        assert [m.param2 for m in v.received("COMMAND_LONG")] == [6.0, 6.0]
    finally:
        link.close()
        v.close()


@arun
async def test_command_times_out_after_all_retries() -> None:
    p = await connect()
    link, v = p.link, p.vehicle
    try:
        await handshake(p)
        t0 = time.monotonic()
        with pytest.raises(LinkTimeout, match=r"DO_SET_MODE \(176\).*no COMMAND_ACK after 3 tries"):
            await link.command_long(MavCmd.DO_SET_MODE, (1, 6, 0), timeout_s=0.1, retries=2)
        elapsed = time.monotonic() - t0
        assert elapsed >= 0.3  # 3 tries x 0.1 s, never early
        assert [m.confirmation for m in v.received("COMMAND_LONG")] == [0, 1, 2]
    finally:
        link.close()
        v.close()


@arun
async def test_in_progress_keeps_waiting_without_resending() -> None:
    p = await connect()
    link, v = p.link, p.vehicle
    try:
        await handshake(p)
        # IN_PROGRESS at once, progress again at 0.15 s, final ACCEPTED at 0.3 s: all later
        # than timeout_s = 0.1, so a plain wait would have resent/timed out.
        v.on_command[mavlink.MAV_CMD_NAV_TAKEOFF] = lambda m: [(0.0, MavResult.IN_PROGRESS, 10),
                                      (0.15, MavResult.IN_PROGRESS, 60),
                                      (0.3, MavResult.ACCEPTED, 100)]
        progress: list[int] = []
        ack = await link.takeoff(timeout_s=0.1, retries=3, in_progress_timeout_s=1.0,
                                 on_progress=lambda a: progress.append(a.progress))
        assert ack.accepted and ack.progress == 100
        assert progress == [10, 60]
        (cmd,) = v.received("COMMAND_LONG")  # never resent
        assert cmd.confirmation == 0
        assert math.isnan(cmd.param5) and math.isnan(cmd.param6) and math.isnan(cmd.param7)
        # IN_PROGRESS then silence -> time-out naming it
        v.on_command[mavlink.MAV_CMD_NAV_LAND] = lambda m: [(0.0, MavResult.IN_PROGRESS, 5)]
        with pytest.raises(LinkTimeout, match="IN_PROGRESS, then no final"):
            await link.land(timeout_s=0.1, in_progress_timeout_s=0.2)
    finally:
        link.close()
        v.close()


@arun
async def test_rejected_command_returns_ack_or_raises_with_check() -> None:
    p = await connect()
    link, v = p.link, p.vehicle
    try:
        await handshake(p)
        v.on_command[mavlink.MAV_CMD_COMPONENT_ARM_DISARM] = lambda m: [(0.0, MavResult.TEMPORARILY_REJECTED, 0)]
        ack = await link.arm(timeout_s=0.5)
        assert ack.result == MavResult.TEMPORARILY_REJECTED and not ack.accepted
        with pytest.raises(CommandRejected, match="TEMPORARILY_REJECTED") as info:
            await link.arm(force=True, timeout_s=0.5, check=True)
        assert info.value.ack.command == 400
        assert [m.param2 for m in v.received("COMMAND_LONG")] == [0.0, 21196.0]
    finally:
        link.close()
        v.close()


@arun
async def test_set_message_interval_and_request_message_params() -> None:
    p = await connect()
    link, v = p.link, p.vehicle
    try:
        await handshake(p)
        for cmd in (511, 512):
            v.on_command[cmd] = lambda m: [(0.0, 0, 0)]
        await link.set_message_interval("ATTITUDE", 250)
        await link.set_message_interval(32, 0)
        await link.set_message_interval("HIGHRES_IMU", None)
        await link.request_message("AUTOPILOT_VERSION")
        cmds = v.received("COMMAND_LONG")
        assert [(c.command, c.param1, c.param2) for c in cmds] == [
            (511, 30.0, 4000.0),  # 250 Hz = 4000 us
            (511, 32.0, -1.0),  # 0 Hz: stop
            (511, 105.0, 0.0),  # None: default rate
            (512, 148.0, 0.0),
        ]
        with pytest.raises(ValueError):
            await link.set_message_interval("ATTITUDE", -5)
    finally:
        link.close()
        v.close()


@arun
async def test_concurrent_commands_with_different_ids() -> None:
    p = await connect()
    link, v = p.link, p.vehicle
    try:
        await handshake(p)
        v.on_command[mavlink.MAV_CMD_DO_SET_MODE] = lambda m: [(0.1, 0, 0)]
        v.on_command[mavlink.MAV_CMD_SET_MESSAGE_INTERVAL] = lambda m: [(0.0, 0, 0)]
        a, b = await asyncio.gather(link.set_mode("OFFBOARD", timeout_s=1.0),
                                    link.set_message_interval("ATTITUDE", 100, timeout_s=1.0))
        assert (a.command, b.command) == (176, 511)
    finally:
        link.close()
        v.close()


# --- parameters -----------------------------------------------------------------------------------

@arun
async def test_get_param_with_retry_and_timeout() -> None:
    p = await connect()
    link, v = p.link, p.vehicle
    try:
        await handshake(p)
        v.ignore_param_requests = 1  # first request lost
        pv = await link.get_param("MPC_THR_HOVER", timeout_s=0.15, retries=2)
        assert isinstance(pv, ParamValue) and pv.value == 0.5 and pv.name == "MPC_THR_HOVER"
        assert len(v.received("PARAM_REQUEST_READ")) == 2
        with pytest.raises(LinkTimeout, match="NO_SUCH_PARAM: no PARAM_VALUE after 2 requests"):
            await link.get_param("NO_SUCH_PARAM", timeout_s=0.1, retries=1)
    finally:
        link.close()
        v.close()


# --- link quality counters ------------------------------------------------------------------------

@arun
async def test_bad_crc_and_sequence_gap_counters_over_udp() -> None:
    p = await connect()
    link, v = p.link, p.vehicle
    try:
        await handshake(p)
        base = link.stats
        marker = link.messages(LocalPosition)
        bad = bytearray(v.frame(v.mav.attitude_encode(1, 0.5, 0.5, 0.5, 0, 0, 0)))
        bad[-3] ^= 0x55  # corrupt the payload
        v.send_bytes(bytes(bad))
        v.mav.seq = (v.mav.seq + 5) % 256  # 5 frames "lost" in the air
        v.send(v.mav.local_position_ned_encode(0, 0, 0, 0, 0, 0, 0))
        await marker.get(2.0)
        s = link.stats
        assert s.bad_crc - base.bad_crc == 1
        # the corrupted frame's sequence number + the 5 skipped ones
        assert s.dropped - base.dropped == 6
        v.send_bytes(b"\x01\x02garbage")
        v.send(v.mav.local_position_ned_encode(0, 0, 0, 0, 0, 0, 0))
        await marker.get(2.0)
        assert link.stats.bad_data - base.bad_data == 1
    finally:
        link.close()
        v.close()


# --- STATUSTEXT ---------------------------------------------------------------------------------

@arun
async def test_statustext_chunking_both_ways() -> None:
    p = await connect()
    link, v = p.link, p.vehicle
    try:
        await handshake(p)
        text = "long_sweep: EXCITE phase started, amplitude 0.05 rad/s, 60.0 s, ramp 2 s"
        link.send_statustext(text, severity=5)
        await v.until(lambda: len(v.received("STATUSTEXT")) == 2)
        chunks = v.received("STATUSTEXT")
        assert [c.chunk_seq for c in chunks] == [0, 1] and chunks[0].id == chunks[1].id != 0
        assert "".join(c.text for c in chunks) == text and chunks[0].severity == 5
        # the vehicle sends a 2-chunk text: the link delivers the reassembled one
        done = link.messages(StatusText, predicate=lambda m: m.complete)
        msg = b"Failsafe enabled: no offboard signal; switching to Hold mode now, RC ok"
        v.send(v.mav.statustext_encode(4, msg[:50], 7, 0))
        v.send(v.mav.statustext_encode(4, msg[50:], 7, 1))
        st = await done.get(2.0)
        assert st.text == msg.decode() and st.severity == 4 and st.severity_name == "WARNING"
    finally:
        link.close()
        v.close()


# --- our heartbeat, setpoint adapters, udpout, serial ---------------------------------------------

@arun
async def test_heartbeat_loop_and_setpoint_adapters() -> None:
    p = await connect()
    link, v = p.link, p.vehicle
    try:
        await handshake(p)
        task = asyncio.ensure_future(link.heartbeat_loop(period_s=0.02))
        await v.until(lambda: len(v.received("HEARTBEAT")) >= 3)
        task.cancel()
        hb = v.received("HEARTBEAT")[0]
        assert (hb.type, hb.autopilot, hb.get_srcSystem(), hb.get_srcComponent()) == (18, 8, 1, 191)

        @dataclass(frozen=True)
        class RatesCommand:  # shape of control/types.py
            roll_rate_rad_s: float
            pitch_rate_rad_s: float
            yaw_rate_rad_s: float
            thrust: float

        @dataclass(frozen=True)
        class TorqueCommand:
            roll: float
            pitch: float
            yaw: float
            thrust: float

        link.send_setpoint(RatesCommand(0.1, 0.2, 0.3, 0.45))
        link.send_setpoint(TorqueCommand(0.01, -0.02, 0.03, 0.41))
        link.send_attitude(0.0, 0.0, math.pi / 2, 0.4)
        link.send_velocity(1.0, 0.0, -0.5, yaw_rad=0.2)
        await v.until(lambda: len(v.received("SET_ATTITUDE_TARGET")) == 2
                      and bool(v.received("SET_ACTUATOR_CONTROL_TARGET"))
                      and bool(v.received("SET_POSITION_TARGET_LOCAL_NED")))
        rates, att = v.received("SET_ATTITUDE_TARGET")
        assert rates.type_mask == 128 and rates.body_yaw_rate == pytest.approx(0.3)
        assert att.type_mask == 7 and att.q[3] == pytest.approx(math.sqrt(0.5))
        act = v.received("SET_ACTUATOR_CONTROL_TARGET")[0]
        assert act.controls[:4] == pytest.approx([0.01, -0.02, 0.03, 0.41])
        vel = v.received("SET_POSITION_TARGET_LOCAL_NED")[0]
        assert (vel.type_mask, vel.vx, vel.vz) == (2503, 1.0, -0.5)
        with pytest.raises(TypeError):
            link.send_setpoint(object())
        with pytest.raises(ValueError, match="unknown output stage 'attitude'"):
            link.send_stage("attitude", 0.0, 0.0, 0.0, 0.5)
        assert setpoint_values(TorqueCommand(0.01, -0.02, 0.03, 0.41)) == (
            "torque", (0.01, -0.02, 0.03, 0.41))
        assert setpoint_values(RatesCommand(0.1, 0.2, 0.3, 0.45))[0] == "rates"
    finally:
        link.close()
        v.close()


@arun
async def test_udpout_link_command_round_trip() -> None:
    p = await connect("udpout")
    link, v = p.link, p.vehicle
    try:
        v.on_command[mavlink.MAV_CMD_DO_SET_MODE] = lambda m: [(0.0, 0, 0)]
        ack = await link.set_mode("AUTO.LOITER", timeout_s=0.5)  # link speaks first
        assert ack.accepted
        with link.messages(Heartbeat) as hbs:
            v.send(v.heartbeat())
            assert (await hbs.get(2.0)).mode_name == "AUTO.LOITER"
    finally:
        link.close()
        v.close()


@arun
async def test_serial_link_over_pty() -> None:
    master, slave = os.openpty()
    link = await VehicleLink.open(f"serial://{os.ttyname(slave)}:921600")
    v = mavlink.MAVLink(None, 1, 1)
    loop = asyncio.get_running_loop()
    try:
        with link.messages(Heartbeat) as hbs:
            hb = v.heartbeat_encode(2, 12, 129, OFFBOARD, 4).pack(v)
            os.write(master, hb[:7])  # a frame split over two reads is reassembled (stream)
            os.write(master, hb[7:])
            assert (await hbs.get(2.0)).is_offboard
        link.send_statustext("hello over serial")
        readable = asyncio.Event()
        loop.add_reader(master, readable.set)
        rx = mavlink.MAVLink(None, 9, 9)
        got: list[Any] = []
        while not got:
            readable.clear()
            await asyncio.wait_for(readable.wait(), 2)
            got += rx.parse_buffer(os.read(master, 1024)) or []
        loop.remove_reader(master)
        assert got[0].get_type() == "STATUSTEXT" and got[0].text == "hello over serial"
    finally:
        link.close()
        os.close(master)
        os.close(slave)


@arun
async def test_tcp_link_loss_fails_pending_request() -> None:
    writers: list[asyncio.StreamWriter] = []
    got_command = asyncio.Event()
    v = mavlink.MAVLink(None, 1, 1)

    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        writers.append(writer)
        writer.write(v.heartbeat_encode(2, 12, 1, OFFBOARD, 4).pack(v))  # at once, on connect
        while data := await reader.read(1024):
            if any(m.get_type() == "COMMAND_LONG" for m in v.parse_buffer(data) or []):
                got_command.set()

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    link = await VehicleLink.open(f"tcp://127.0.0.1:{port}")
    try:
        if link.latest(Heartbeat) is None:  # bytes sent on accept may beat open() returning
            await link.wait_heartbeat(2.0)
        assert link.latest(Heartbeat).is_offboard  # type: ignore[union-attr]
        pending = asyncio.ensure_future(link.command_long(MavCmd.DO_SET_MODE, (1, 6, 0), timeout_s=5.0))
        await asyncio.wait_for(got_command.wait(), 2)
        writers[0].close()
        with pytest.raises(LinkError, match="link lost"):
            await asyncio.wait_for(pending, 2)
        assert isinstance(await link.wait_closed(), LinkError)
    finally:
        link.close()
        server.close()
        await server.wait_closed()


@arun
async def test_open_rejects_bad_connection_string() -> None:
    with pytest.raises(LinkError, match="bad connection string 'udpin://0.0.0.0'"):
        await VehicleLink.open("udpin://0.0.0.0")


@arun
async def test_from_config_uses_ids_and_command_defaults() -> None:
    from antx_offboard.config import LinkConfig

    v = await FakeVehicle.start()
    cfg = LinkConfig(connect=f"udpout://127.0.0.1:{v.port}", sysid=1, compid=192,
                     target_sysid=1, target_compid=1, command_timeout_s=0.1, command_retries=1)
    link = await VehicleLink.from_config(cfg)
    try:
        assert (link.compid, link.command_timeout_s, link.command_retries) == (192, 0.1, 1)
        with pytest.raises(LinkTimeout, match="after 2 tries"):
            await link.command_long(MavCmd.COMPONENT_ARM_DISARM, (1,))  # config defaults: 2 tries of 0.1 s
        assert [m.get_srcComponent() for m in v.received("COMMAND_LONG")] == [192, 192]
    finally:
        link.close()
        v.close()
    with pytest.raises(LinkError, match="link.connect is empty"):
        await VehicleLink.from_config(LinkConfig(connect=""))
