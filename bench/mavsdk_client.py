"""A MAVSDK-Python offboard script, as users write them, for the benchmark (not a test).

Native binding (``mavsdk`` >= 4, ctypes over the C++ library, ``mavsdk.asyncio`` API). The same
loop, with the classic gRPC API (``mavsdk-grpc`` + its bundled ``mavsdk_server``), is in
``bench/mavsdk_grpc_client.py``; both share everything here except the adapter class, so they
fly the same stream of setpoints.

What it does: connect, ask for ATTITUDE and LOCAL_POSITION_NED at the target rate
(``telemetry.set_rate_*``), wait for a local position, arm, send a first attitude-rate + thrust
setpoint, ``offboard.start()``, then run an asyncio loop that calls
``offboard.set_attitude_rate(AttitudeRate(roll, pitch, yaw, thrust))`` at the target rate,
computed from the newest telemetry received through the plugin's subscriptions (a simple hover
hold: level the attitude, climb to ``--altitude`` and hold it). ``offboard.stop()`` at the end.

``--mode sample`` (default) answers each new attitude sample as soon as it arrives (with a
1.5-period watchdog), the same scheduling as the antx daemon, so MAVSDK gets its best latency;
``--mode timer`` is the classic ``while True: set(...); await asyncio.sleep(1/rate)`` script.

Stdout: JSON lines; ``{"event": "offboard", "t": <unix s>}`` when OFFBOARD is started, and one
``{"event": "result", ...}`` at the end with the client-side counters (calls, call time, misses).
The benchmark measures at the emulator side / on the wire, not from these numbers.

Only the standard library and the MAVSDK package are imported (the gRPC variant runs in its own
virtual environment without antx_offboard).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import sys
import time

HOVER_THRUST = 0.41      # g / |Z_d| of the identified ANT-X model (the emulator's MPC_THR_HOVER)


def emit(obj: dict) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def pct(values: list[float], p: float) -> float:
    if not values:
        return math.nan
    s = sorted(values)
    return s[min(len(s) - 1, max(0, math.ceil(len(s) * p / 100.0) - 1))]


class Hover:
    """Level the attitude with body-rate setpoints, climb to ``altitude_m`` and hold it."""

    def __init__(self, altitude_m: float) -> None:
        self.z_ref = -altitude_m
        self.i = 0.0
        self.t_last: float | None = None

    def command(self, roll_deg: float, pitch_deg: float, z_m: float, vz_m_s: float, now: float) -> tuple[float, float, float, float]:
        dt = 0.0 if self.t_last is None else min(0.05, now - self.t_last)
        self.t_last = now
        vz_ref = max(-1.0, min(1.0, 1.0 * (self.z_ref - z_m)))
        err = vz_m_s - vz_ref               # > 0: sinking faster than wanted -> more thrust
        if math.isfinite(err):
            self.i = max(-0.2, min(0.2, self.i + 0.1 * err * dt))
        else:
            err = 0.0
        thrust = max(0.05, min(0.9, HOVER_THRUST + 0.15 * err + self.i))
        p = -4.0 * roll_deg if math.isfinite(roll_deg) else 0.0
        q = -4.0 * pitch_deg if math.isfinite(pitch_deg) else 0.0
        return p, q, 0.0, thrust


class Latest:
    def __init__(self) -> None:
        self.roll_deg = math.nan
        self.pitch_deg = math.nan
        self.att_t_us = 0
        self.att_count = 0
        self.z_m = 0.0
        self.vz_m_s = 0.0
        self.pos_count = 0
        self.event = asyncio.Event()


class NativeApi:
    """``mavsdk`` >= 4 (native binding), its ``mavsdk.asyncio`` wrapper."""

    name = "mavsdk"

    async def connect(self, url: str, timeout_s: float) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.offboard import AttitudeRate, OffboardAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        self.AttitudeRate = AttitudeRate
        cfg = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        self.mavsdk = Mavsdk(cfg)
        await self.mavsdk.add_any_connection(url)
        system = await self.mavsdk.first_autopilot(timeout_s=timeout_s)
        if system is None:
            raise RuntimeError(f"no autopilot on {url} within {timeout_s:g} s")
        self.system = system
        self.telemetry = TelemetryAsync(system)
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)

    async def set_rates(self, hz: float) -> None:
        await self.telemetry.set_rate_attitude_euler(hz)
        await self.telemetry.set_rate_position_velocity_ned(hz)

    def attitude_stream(self):
        return self.telemetry.subscribe_attitude_euler()

    def position_stream(self):
        return self.telemetry.subscribe_position_velocity_ned()

    def health_stream(self):
        return self.telemetry.subscribe_health()

    def close(self) -> None:
        with contextlib.suppress(Exception):    # already gone: nothing to release
            self.mavsdk.destroy()


async def _drain_attitude(api, latest: Latest) -> None:
    async for a in api.attitude_stream():
        latest.roll_deg, latest.pitch_deg, latest.att_t_us = a.roll_deg, a.pitch_deg, a.timestamp_us
        latest.att_count += 1
        latest.event.set()


async def _drain_position(api, latest: Latest) -> None:
    async for pv in api.position_stream():
        latest.z_m, latest.vz_m_s = pv.position.down_m, pv.velocity.down_m_s
        latest.pos_count += 1


async def _wait_local_position(api, timeout_s: float) -> None:
    async def wait():
        async for h in api.health_stream():
            if h.is_local_position_ok and getattr(h, "is_armable", True):
                return
    await asyncio.wait_for(wait(), timeout_s)


async def fly(api, args: argparse.Namespace) -> dict:
    period = 1.0 / args.rate
    t_start = time.monotonic()
    await api.connect(args.connect, args.timeout)
    await api.set_rates(args.rate)
    latest = Latest()
    tasks = [asyncio.create_task(_drain_attitude(api, latest)), asyncio.create_task(_drain_position(api, latest))]
    await _wait_local_position(api, args.timeout)
    await api.action.arm()
    hover = Hover(args.altitude)
    await api.offboard.set_attitude_rate(api.AttitudeRate(0.0, 0.0, 0.0, HOVER_THRUST))
    await api.offboard.start()
    emit({"event": "offboard", "t": time.time(), "setup_s": time.monotonic() - t_start})
    calls: list[float] = []
    misses = 0
    errors = 0
    n = 0
    t_end = time.monotonic() + args.climb + args.duration
    next_t = time.monotonic()
    last_seen = latest.att_count
    while True:
        now = time.monotonic()
        if now >= t_end:
            break
        if args.mode == "sample":
            if latest.att_count == last_seen:
                latest.event.clear()
                try:
                    await asyncio.wait_for(latest.event.wait(), 1.5 * period)
                except TimeoutError:
                    misses += 1
            last_seen = latest.att_count
        else:
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            elif delay < -0.5 * period:
                misses += 1
                if delay < -period:
                    next_t = time.monotonic()
        p, q, r, thrust = hover.command(latest.roll_deg, latest.pitch_deg, latest.z_m, latest.vz_m_s, time.monotonic())
        t0 = time.perf_counter()
        try:
            await api.offboard.set_attitude_rate(api.AttitudeRate(p, q, r, thrust))
        except Exception:  # noqa: BLE001 - counted: a refused setpoint is a figure, not a crash
            errors += 1
        calls.append(time.perf_counter() - t0)
        n += 1
    span = time.monotonic() - (t_end - args.climb - args.duration)
    with contextlib.suppress(Exception):        # the result is printed whatever stop() says
        await asyncio.wait_for(api.offboard.stop(), 5.0)
    for t in tasks:
        t.cancel()
    return {
        "event": "result", "api": api.name, "mode": args.mode, "target_hz": args.rate,
        "calls": n, "call_rate_hz": n / span if span > 0 else math.nan, "misses": misses, "errors": errors,
        "call_ms_p50": 1e3 * pct(calls, 50), "call_ms_p99": 1e3 * pct(calls, 99),
        "attitude_samples": latest.att_count, "position_samples": latest.pos_count,
        "final_z_m": latest.z_m,
    }


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--connect", default="udpin://0.0.0.0:14540")
    p.add_argument("--rate", type=float, default=100.0, help="target setpoint rate [Hz]")
    p.add_argument("--duration", type=float, default=10.0, help="measured streaming time [s]")
    p.add_argument("--climb", type=float, default=3.0, help="streaming time before the measurement [s]")
    p.add_argument("--altitude", type=float, default=2.5)
    p.add_argument("--mode", choices=("sample", "timer"), default="sample")
    p.add_argument("--timeout", type=float, default=30.0)
    return p.parse_args(argv)


def main(api_factory, argv: list[str] | None = None) -> int:
    args = parse(argv)
    api = api_factory()
    try:
        result = asyncio.run(fly(api, args))
    except Exception as e:  # noqa: BLE001 - one line, the harness records it
        emit({"event": "error", "api": api.name, "error": f"{type(e).__name__}: {e}"})
        return 1
    finally:
        api.close()
    emit(result)
    return 0


if __name__ == "__main__":
    sys.exit(main(NativeApi))
