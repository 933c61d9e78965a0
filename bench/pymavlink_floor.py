"""The Python floor of the closed-loop benchmark: a bare pymavlink asyncio loop (not a test).

It does what every client of the bench does to get telemetry and into OFFBOARD, mirroring
``bench/mavsdk_client.py`` so the measured window (the OFFBOARD span) is the same: wait for the
vehicle's HEARTBEAT, ask for ATTITUDE and LOCAL_POSITION_NED at the target rate
(SET_MESSAGE_INTERVAL), wait for a local position, arm (retried while the estimator is not
ready), stream attitude-rate + thrust setpoints, then DO_SET_MODE OFFBOARD. After that it only
answers each ATTITUDE with one SET_ATTITUDE_TARGET (body rates + thrust, attitude ignored, as our
daemon sends in the rates stage), computed by the same hover hold as the MAVSDK clients
(``mavsdk_client.Hover``: a few float operations). Nothing else runs: no heartbeat, no watchdog,
no log. Every datagram is parsed by pymavlink (``MAVLink.parse_buffer``), every setpoint packed
and sent by it (``MAVLink.set_attitude_target_send`` into the asyncio datagram transport).

So its latency (one UDP round trip, pymavlink parse + pack, an asyncio wake-up) is what plain
Python on this machine costs; the harness reports ours against it.

    python bench/pymavlink_floor.py --connect udpin://0.0.0.0:14540 --rate 250 --duration 8

Stdout: JSON lines like the MAVSDK clients: ``{"event": "offboard", ...}`` when OFFBOARD is
accepted and one ``{"event": "result", ...}`` (or ``{"event": "error", ...}``) at the end.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import sys
import time
from typing import Any

try:                                    # ``python bench/pymavlink_floor.py`` (the harness)
    from mavsdk_client import HOVER_THRUST, Hover, emit
except ImportError:                     # ``import bench.pymavlink_floor`` (tests)
    from bench.mavsdk_client import HOVER_THRUST, Hover, emit

SYSID, COMPID = 1, 191                  # an onboard computer, as bench/bench_emulator.py
TARGET = (1, 1)                         # the autopilot
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_AUTO, PX4_SUB_LOITER = 4, 3
ATTITUDE_RATES_ONLY = 128               # SET_ATTITUDE_TARGET type_mask: ignore the attitude


def parse_connect(url: str) -> tuple[str, int]:
    """(host, port) to bind from ``udpin://HOST:PORT`` or ``udpin:HOST:PORT``.

    Raises ``ValueError`` with a one-line reason for anything else (only UDP servers: the
    emulator sends to the client's port, as PX4 SITL does).
    """
    for prefix in ("udpin://", "udpin:", "udp://"):
        if url.startswith(prefix):
            rest = url[len(prefix):]
            break
    else:
        raise ValueError(f"--connect {url!r}: expected udpin://HOST:PORT")
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        raise ValueError(f"--connect {url!r}: expected udpin://HOST:PORT")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"--connect {url!r}: port {port!r} is not a number") from None
    if not 0 < p < 65536:
        raise ValueError(f"--connect {url!r}: port {p} out of range 1..65535")
    return host, p


def interval_us(rate_hz: float) -> float:
    """SET_MESSAGE_INTERVAL's interval [us] for a stream rate [Hz]."""
    return 1e6 / rate_hz


class Floor(asyncio.DatagramProtocol):
    """The whole client: parse each datagram, answer ATTITUDE while ``streaming``."""

    def __init__(self, altitude_m: float) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self.m = mavlink2
        self.mav = mavlink2.MAVLink(self, SYSID, COMPID)    # file=self: write() sends
        self.mav.robust_parsing = True
        self.hover = Hover(altitude_m)
        self.transport: asyncio.DatagramTransport | None = None
        self.peer: tuple[str, int] | None = None
        self.streaming = False
        self.z_m = 0.0
        self.vz_m_s = 0.0
        self.attitude_samples = 0
        self.position_samples = 0
        self.answers = 0
        self.custom_mode = 0
        self.acks: dict[int, asyncio.Future] = {}
        self.heartbeat = asyncio.get_running_loop().create_future()
        self.position = asyncio.get_running_loop().create_future()

    # transport side ------------------------------------------------------------------------

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def write(self, buf: bytes) -> None:                    # pymavlink's ``file``
        if self.transport is not None and self.peer is not None:
            self.transport.sendto(buf, self.peer)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        msgs = self.mav.parse_buffer(data)
        if not msgs:
            return
        m = self.m
        for msg in msgs:
            mid = msg.get_msgId()
            if mid == m.MAVLINK_MSG_ID_ATTITUDE:
                self.attitude_samples += 1
                if self.streaming:
                    p, q, r, thrust = self.hover.command(msg.roll, msg.pitch, self.z_m, self.vz_m_s,
                                                         time.monotonic())
                    self.mav.set_attitude_target_send(msg.time_boot_ms, *TARGET, ATTITUDE_RATES_ONLY,
                                                      (1.0, 0.0, 0.0, 0.0), p, q, r, thrust)
                    self.answers += 1
            elif mid == m.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                self.z_m, self.vz_m_s = msg.z, msg.vz
                self.position_samples += 1
                if not self.position.done():
                    self.position.set_result(None)
            elif mid == m.MAVLINK_MSG_ID_HEARTBEAT:
                if msg.get_srcComponent() == 1:
                    self.custom_mode = msg.custom_mode
                    if self.peer is None:
                        self.peer = addr
                    if not self.heartbeat.done():
                        self.heartbeat.set_result(None)
            elif mid == m.MAVLINK_MSG_ID_COMMAND_ACK:
                fut = self.acks.pop(msg.command, None)
                if fut is not None and not fut.done():
                    fut.set_result(msg.result)

    # commands ------------------------------------------------------------------------------

    async def command(self, cmd: int, *params: float, timeout_s: float = 1.0) -> int | None:
        """COMMAND_LONG and its COMMAND_ACK result (None if none came within ``timeout_s``)."""
        fut = asyncio.get_running_loop().create_future()
        self.acks[cmd] = fut
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.mav.command_long_send(*TARGET, cmd, 0, *p)
        try:
            return await asyncio.wait_for(fut, timeout_s)
        except TimeoutError:
            return None
        finally:
            self.acks.pop(cmd, None)

    async def until_accepted(self, what: str, cmd: int, *params: float, timeout_s: float) -> None:
        """Repeat a command every 0.25 s until ACCEPTED (the emulator refuses arming until its
        estimator is ready, and OFFBOARD until it has seen setpoints)."""
        t_end = time.monotonic() + timeout_s
        while True:
            res = await self.command(cmd, *params)
            if res == self.m.MAV_RESULT_ACCEPTED:
                return
            if time.monotonic() >= t_end:
                raise RuntimeError(f"{what} not accepted within {timeout_s:g} s (last result {res})")
            await asyncio.sleep(0.25)


async def fly(args: argparse.Namespace) -> dict:
    host, port = parse_connect(args.connect)
    t_start = time.monotonic()
    loop = asyncio.get_running_loop()
    transport, fl = await loop.create_datagram_endpoint(lambda: Floor(args.altitude), local_addr=(host, port))
    m = fl.m
    try:
        await asyncio.wait_for(fl.heartbeat, args.timeout)
    except TimeoutError:
        raise RuntimeError(f"no HEARTBEAT on {args.connect} within {args.timeout:g} s") from None
    for msg_id in (m.MAVLINK_MSG_ID_ATTITUDE, m.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
        await fl.until_accepted("SET_MESSAGE_INTERVAL", m.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id,
                                interval_us(args.rate), timeout_s=args.timeout)
    await asyncio.wait_for(fl.position, args.timeout)
    await fl.until_accepted("arming", m.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=args.timeout)
    fl.streaming = True                 # setpoints before the mode switch, as offboard.start()
    await fl.until_accepted("OFFBOARD", m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            PX4_MAIN_OFFBOARD, timeout_s=args.timeout)
    t_off = time.monotonic()
    emit({"event": "offboard", "t": time.time(), "setup_s": t_off - t_start})
    n0 = fl.answers
    await asyncio.sleep(args.climb + args.duration)
    span = time.monotonic() - t_off
    answers = fl.answers - n0
    fl.streaming = False
    await fl.command(m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_AUTO,
                     PX4_SUB_LOITER, timeout_s=2.0)
    transport.close()
    return {"event": "result", "api": "pymavlink", "mode": "sample", "target_hz": args.rate,
            "calls": answers, "call_rate_hz": answers / span if span > 0 else math.nan,
            "attitude_samples": fl.attitude_samples, "position_samples": fl.position_samples,
            "final_z_m": fl.z_m, "hover_thrust": HOVER_THRUST}


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (the MAVSDK clients' options, without ``--mode``)."""
    p = argparse.ArgumentParser(prog="pymavlink_floor.py", description=__doc__.splitlines()[0])
    p.add_argument("--connect", default="udpin://0.0.0.0:14540", help="udpin://HOST:PORT to bind")
    p.add_argument("--rate", type=float, default=100.0, help="telemetry and setpoint rate [Hz]")
    p.add_argument("--duration", type=float, default=10.0, help="measured streaming time [s]")
    p.add_argument("--climb", type=float, default=3.0, help="streaming time before the measurement [s]")
    p.add_argument("--altitude", type=float, default=2.5, help="hover height [m]")
    p.add_argument("--timeout", type=float, default=30.0, help="time-out of each set-up step [s]")
    args = p.parse_args(argv)
    try:
        parse_connect(args.connect)
    except ValueError as e:
        p.error(str(e))
    for name in ("rate", "duration", "timeout"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            p.error(f"--{name} must be > 0 (got {v:g})")
    if not (math.isfinite(args.climb) and args.climb >= 0):
        p.error(f"--climb must be >= 0 (got {args.climb:g})")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    try:
        result = asyncio.run(fly(args))
    except Exception as e:  # noqa: BLE001 - one line, the harness records it
        emit({"event": "error", "api": "pymavlink", "error": f"{type(e).__name__}: {e}"})
        return 1
    emit(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
