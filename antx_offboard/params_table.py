"""A PX4-style parameter table: typed parameters with ranges and PX4's wire encoding.

PX4 sends INT32 parameters "bytewise" (the int's four bytes reinterpreted as the float field of
PARAM_VALUE, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), REAL32 ones as plain floats. Pure:
the emulator's parameter server and the ``serve`` component's (compid 191) both use it.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

__all__ = ["INT32", "REAL32", "Param", "ParamServer"]

INT32 = 6    # MAV_PARAM_TYPE_INT32
REAL32 = 9   # MAV_PARAM_TYPE_REAL32


@dataclass
class Param:
    name: str
    value: float
    type: int = REAL32
    min: float = -math.inf
    max: float = math.inf

    def wire_value(self) -> float:
        if self.type == INT32:
            return struct.unpack("<f", struct.pack("<i", int(self.value)))[0]
        return float(self.value)


class ParamServer:
    """Name-ordered parameters; index = position in the declaration order."""

    def __init__(self, params: list[Param]) -> None:
        self._list = list(params)
        self._by_name = {p.name: p for p in self._list}
        self.version = 0          # bumped on every change (for listeners)

    def __len__(self) -> int:
        return len(self._list)

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    def __getitem__(self, name: str) -> float:
        return self._by_name[name].value

    def items(self) -> list[tuple[int, Param]]:
        return list(enumerate(self._list))

    def get(self, name: str) -> Param | None:
        return self._by_name.get(name)

    def index_of(self, name: str) -> int:
        return self._list.index(self._by_name[name])

    def by_index(self, index: int) -> Param | None:
        return self._list[index] if 0 <= index < len(self._list) else None

    def set_from_wire(self, name: str, wire_value: float, wire_type: int) -> Param | None:
        """PARAM_SET: decode (bytewise for INT32), clamp to range. None if unknown."""
        p = self._by_name.get(name)
        if p is None:
            return None
        if p.type == INT32:
            if wire_type == INT32:
                v = float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
            else:
                v = float(round(wire_value))
        else:
            v = float(wire_value)
        if not math.isfinite(v):
            return p
        p.value = min(p.max, max(p.min, v))
        self.version += 1
        return p

    def set(self, name: str, value: float) -> None:
        p = self._by_name[name]
        p.value = min(p.max, max(p.min, float(value)))
        self.version += 1
