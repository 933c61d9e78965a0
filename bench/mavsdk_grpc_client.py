"""The benchmark's MAVSDK-Python offboard script on the classic gRPC API (``mavsdk-grpc``).

Same loop and setpoint stream as ``bench/mavsdk_client.py`` (imported from beside this file); only
the adapter differs: ``mavsdk_grpc.System`` starts its bundled ``mavsdk_server`` as a child process
and talks to it over gRPC. Runs in its own virtual environment (``bench/.venv-grpc``, created by
the harness) since it must not share one with the native ``mavsdk`` >= 4 package.
"""

from __future__ import annotations

import contextlib
import os
import socket
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from mavsdk_client import main


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class GrpcApi:
    name = "mavsdk_grpc"

    async def connect(self, url: str, timeout_s: float) -> None:
        import asyncio

        from mavsdk_grpc import System
        from mavsdk_grpc.offboard import AttitudeRate

        self.AttitudeRate = AttitudeRate
        self.drone = System(port=_free_tcp_port())
        await self.drone.connect(system_address=url)

        async def connected() -> None:
            async for state in self.drone.core.connection_state():
                if state.is_connected:
                    return

        await asyncio.wait_for(connected(), timeout_s)
        self.telemetry = self.drone.telemetry
        self.action = self.drone.action
        self.offboard = self.drone.offboard

    async def set_rates(self, hz: float) -> None:
        await self.telemetry.set_rate_attitude_euler(hz)
        await self.telemetry.set_rate_position_velocity_ned(hz)

    def attitude_stream(self):
        return self.telemetry.attitude_euler()

    def position_stream(self):
        return self.telemetry.position_velocity_ned()

    def health_stream(self):
        return self.telemetry.health()

    def close(self) -> None:
        with contextlib.suppress(Exception):    # already gone: nothing to stop
            self.drone._stop_mavsdk_server()


if __name__ == "__main__":
    sys.exit(main(GrpcApi))
