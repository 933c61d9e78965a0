"""PX4 flight modes as they appear on the wire.

custom_mode = main_mode << 16 | sub_mode << 24 (PX4 src/modules/commander/px4_custom_mode.h).
HEARTBEAT base_mode as PX4 encodes it (src/modules/mavlink/streams/HEARTBEAT.hpp):
CUSTOM_MODE_ENABLED always, SAFETY_ARMED when armed, MANUAL_INPUT_ENABLED when the mode uses
sticks, STABILIZE_ENABLED when attitude is controlled, and AUTO|GUIDED|STABILIZE in auto modes.
"""

from __future__ import annotations

from enum import Enum

__all__ = ["Mode", "custom_mode", "mode_from_custom", "parse_mode", "base_mode_flags"]

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 1, 2, 3, 4, 5, 6, 7
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6

# MAV_MODE_FLAG bits
CUSTOM_MODE_ENABLED = 1
AUTO_ENABLED = 4
GUIDED_ENABLED = 8
STABILIZE_ENABLED = 16
MANUAL_INPUT_ENABLED = 64
SAFETY_ARMED = 128


class Mode(Enum):
    """PX4 navigation states the emulator implements: value = (main_mode, sub_mode)."""

    MANUAL = (MAIN_MANUAL, 0)
    ALTCTL = (MAIN_ALTCTL, 0)
    POSCTL = (MAIN_POSCTL, 0)
    AUTO_MISSION = (MAIN_AUTO, SUB_MISSION)
    AUTO_LOITER = (MAIN_AUTO, SUB_LOITER)
    AUTO_RTL = (MAIN_AUTO, SUB_RTL)
    AUTO_TAKEOFF = (MAIN_AUTO, SUB_TAKEOFF)
    AUTO_LAND = (MAIN_AUTO, SUB_LAND)
    ACRO = (MAIN_ACRO, 0)
    OFFBOARD = (MAIN_OFFBOARD, 0)
    STABILIZED = (MAIN_STABILIZED, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @property
    def label(self) -> str:
        return self.name.replace("AUTO_", "AUTO.")

    @property
    def is_auto(self) -> bool:
        return self.value[0] == MAIN_AUTO

    @property
    def manual_input(self) -> bool:
        return self in (Mode.MANUAL, Mode.ALTCTL, Mode.POSCTL, Mode.ACRO, Mode.STABILIZED)


def custom_mode(mode: Mode) -> int:
    return mode.custom_mode


def mode_from_custom(main: int, sub: int) -> Mode | None:
    """PX4's DO_SET_MODE mapping (Commander::handle_command): AUTO without sub -> MISSION."""
    if main == MAIN_AUTO:
        if sub == 0:
            return Mode.AUTO_MISSION
        for m in Mode:
            if m.value == (MAIN_AUTO, sub):
                return m
        return None
    for m in Mode:
        if m.value[0] == main and m.value[0] != MAIN_AUTO:
            return m
    return None


_ALIASES = {
    "MANUAL": Mode.MANUAL, "ALTCTL": Mode.ALTCTL, "ALTITUDE": Mode.ALTCTL, "POSCTL": Mode.POSCTL,
    "POSITION": Mode.POSCTL, "LOITER": Mode.AUTO_LOITER, "HOLD": Mode.AUTO_LOITER,
    "AUTO.LOITER": Mode.AUTO_LOITER, "RTL": Mode.AUTO_RTL, "AUTO.RTL": Mode.AUTO_RTL,
    "TAKEOFF": Mode.AUTO_TAKEOFF, "AUTO.TAKEOFF": Mode.AUTO_TAKEOFF, "LAND": Mode.AUTO_LAND,
    "AUTO.LAND": Mode.AUTO_LAND, "MISSION": Mode.AUTO_MISSION, "AUTO.MISSION": Mode.AUTO_MISSION,
    "ACRO": Mode.ACRO, "OFFBOARD": Mode.OFFBOARD, "STABILIZED": Mode.STABILIZED,
}


def parse_mode(name: str) -> Mode:
    """A mode by name (POSCTL, LOITER/HOLD, LAND, RTL, TAKEOFF, OFFBOARD, ...); ValueError if unknown."""
    try:
        return _ALIASES[name.strip().upper().replace("_", ".")]
    except KeyError:
        raise ValueError(f"unknown mode {name!r} (known: {', '.join(sorted(_ALIASES))})") from None


def base_mode_flags(mode: Mode, armed: bool, offboard_attitude_controlled: bool) -> int:
    """HEARTBEAT base_mode exactly as PX4 builds it from vehicle_control_mode.

    OFFBOARD: attitude control is on for attitude/velocity/position setpoints (17), off for
    body-rate and actuator setpoints (1).
    """
    flags = CUSTOM_MODE_ENABLED
    if armed:
        flags |= SAFETY_ARMED
    if mode.manual_input:
        flags |= MANUAL_INPUT_ENABLED
    if mode.is_auto:
        flags |= AUTO_ENABLED | GUIDED_ENABLED | STABILIZE_ENABLED
    elif mode == Mode.OFFBOARD:
        if offboard_attitude_controlled:
            flags |= STABILIZE_ENABLED
    elif mode != Mode.ACRO:
        flags |= STABILIZE_ENABLED
    return flags
