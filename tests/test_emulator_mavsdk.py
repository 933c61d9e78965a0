"""The emulator driven by MAVSDK (the real ``mavsdk`` package, native binding, no mock).

Plain MAVSDK usage as in its examples: connect on udpin, wait for the health checks, arm,
offboard with attitude-rate setpoints, climb, stop offboard (MAVSDK switches to Hold), land and
wait for the auto-disarm. Nothing in the client knows it talks to the emulator. Real time.
"""

import asyncio

import pytest
from e2e import free_udp_port

mavsdk = pytest.importorskip("mavsdk")

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import AttitudeRate, OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

from antx_offboard.emulator import EmulatorConfig, EmulatorThread  # noqa: E402


async def _first(gen, pred, timeout, what):
    async def scan():
        async for item in gen:
            if pred(item):
                return item
    try:
        return await asyncio.wait_for(scan(), timeout)
    except TimeoutError:
        raise AssertionError(f"MAVSDK: {what} not seen within {timeout} s") from None


async def _flight(port: int) -> dict:
    seen: dict = {}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpin://0.0.0.0:{port}")
        system = await sdk.first_autopilot(timeout_s=10.0)
        assert system is not None, "no autopilot discovered"
        tel, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)

        await _first(tel.subscribe_health_all_ok(), bool, 15, "health all ok")
        seen["mode_at_boot"] = await _first(tel.subscribe_flight_mode(), lambda m: True, 5, "flight mode")
        seen["attitude"] = await _first(tel.subscribe_attitude_euler(), lambda a: True, 5, "attitude")
        pos0 = await _first(tel.subscribe_position(), lambda p: True, 5, "position")
        seen["position"] = pos0

        await action.arm()
        await _first(tel.subscribe_armed(), bool, 5, "armed")

        await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        await _first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 5, "OFFBOARD")
        await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.55))
        climbed = await _first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 3.0, 15, "climb")
        seen["climbed_m"] = climbed.relative_altitude_m
        await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.41))
        await offboard.stop()
        await _first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 5, "HOLD after offboard stop")

        await action.land()
        await _first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.LAND, 5, "LAND")
        await _first(tel.subscribe_in_air(), lambda a: not a, 40, "landed")
        await _first(tel.subscribe_armed(), lambda a: not a, 10, "auto-disarm")
        seen["final"] = await _first(tel.subscribe_position(), lambda p: True, 5, "position")
    return seen


def test_mavsdk_flies_the_emulator():
    port = free_udp_port()
    cfg = EmulatorConfig(offboard_port=port, gcs_port=free_udp_port(), bind_offboard_port=0, bind_gcs_port=0,
                         home=(47.397742, 8.545594, 488.0))
    with EmulatorThread(cfg) as emu:
        seen = asyncio.run(asyncio.wait_for(_flight(port), 120))
        stats = emu.stats()
    assert seen["mode_at_boot"] == FlightMode.HOLD
    assert abs(seen["attitude"].roll_deg) < 2 and abs(seen["attitude"].pitch_deg) < 2
    assert seen["position"].latitude_deg == pytest.approx(47.397742, abs=1e-5)
    assert seen["position"].absolute_altitude_m == pytest.approx(488.0, abs=0.2)
    assert seen["climbed_m"] > 3.0
    assert abs(seen["final"].relative_altitude_m) < 0.2
    off = stats["links"]["offboard"]
    assert off["setpoint_kinds"].get("rates", 0) > 20           # MAVSDK streams at 20 Hz
    assert off["rx_bad"] == 0
