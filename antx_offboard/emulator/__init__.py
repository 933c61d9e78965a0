"""The bundled PX4-like vehicle: ``antx-offboard emulate``.

Layers: ``vehicle`` (PX4 commander/navigator behaviour around a plant: ``sim.Plant``, the
identified ANT-X, or ``sim.QuadXPlant``, PX4 SIH's quadrotor; ``--vehicle antx|sih_quadx``),
``core`` (MAVLink links, streams, routing, faults, counters; no sockets), ``server`` (asyncio UDP endpoints, real-time or lockstep clock, ready/stats lines).
Shares ``model`` and ``sim`` with the rest of the package, nothing of the controller side.
"""

from .core import EmulatorCore
from .faults import Fault, parse_fault, parse_wind
from .modes import parse_mode
from .server import Emulator, EmulatorConfig, EmulatorThread, build_core
from .vehicle import EmulatedVehicleConfig, Vehicle

__all__ = [
    "EmulatedVehicleConfig",
    "Emulator",
    "EmulatorConfig",
    "EmulatorCore",
    "EmulatorThread",
    "Fault",
    "Vehicle",
    "build_core",
    "parse_fault",
    "parse_mode",
    "parse_wind",
]
