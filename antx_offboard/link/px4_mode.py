"""PX4 flight modes: HEARTBEAT ``custom_mode`` <-> (main, sub) <-> names.

From PX4's ``src/modules/commander/px4_custom_mode.h``: ``union px4_custom_mode`` is
``{uint16 reserved; uint8 main_mode; uint8 sub_mode}`` over a little-endian ``uint32``, so

    custom_mode = main_mode << 16 | sub_mode << 24

e.g. OFFBOARD = 6 << 16 = 393216, AUTO.LOITER = 4 << 16 | 3 << 24 = 50593792.

Note the asymmetry PX4's commander has for ``MAV_CMD_DO_SET_MODE``: there the main and sub mode
travel *unpacked* as param2 and param3 (``uint8_t custom_main_mode = (uint8_t)cmd.param2``), with
param1 = base_mode carrying ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`` (1). :func:`do_set_mode_params`
produces that layout.
"""

from __future__ import annotations

import enum

__all__ = [
    "ACRO",
    "ALTCTL",
    "AUTO_LAND",
    "AUTO_LOITER",
    "AUTO_MISSION",
    "AUTO_READY",
    "AUTO_RTL",
    "AUTO_TAKEOFF",
    "MANUAL",
    "MAV_MODE_FLAG_CUSTOM_MODE_ENABLED",
    "MAV_MODE_FLAG_SAFETY_ARMED",
    "OFFBOARD",
    "POSCTL",
    "STABILIZED",
    "AutoSubMode",
    "MainMode",
    "custom_mode",
    "do_set_mode_params",
    "mode_name",
    "parse_mode",
    "split_custom_mode",
]

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


class MainMode(enum.IntEnum):
    """``PX4_CUSTOM_MAIN_MODE``."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8  # legacy (removed in newer PX4), kept so old logs still name it


class AutoSubMode(enum.IntEnum):
    """``PX4_CUSTOM_SUB_MODE_AUTO`` (sub modes of ``MainMode.AUTO``)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    RTGS = 7
    FOLLOW_TARGET = 8


def custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT/SET_MODE ``custom_mode`` for a PX4 (main, sub) pair."""
    if not 0 <= int(main) <= 255 or not 0 <= int(sub) <= 255:
        raise ValueError(f"PX4 main/sub mode must be 0..255, got {main}/{sub}")
    return (int(main) << 16) | (int(sub) << 24)


def split_custom_mode(mode: int) -> tuple[int, int]:
    """``custom_mode`` -> (main_mode, sub_mode)."""
    return (int(mode) >> 16) & 0xFF, (int(mode) >> 24) & 0xFF


MANUAL = custom_mode(MainMode.MANUAL)
ALTCTL = custom_mode(MainMode.ALTCTL)
POSCTL = custom_mode(MainMode.POSCTL)
ACRO = custom_mode(MainMode.ACRO)
OFFBOARD = custom_mode(MainMode.OFFBOARD)
STABILIZED = custom_mode(MainMode.STABILIZED)
AUTO_READY = custom_mode(MainMode.AUTO, AutoSubMode.READY)
AUTO_TAKEOFF = custom_mode(MainMode.AUTO, AutoSubMode.TAKEOFF)
AUTO_LOITER = custom_mode(MainMode.AUTO, AutoSubMode.LOITER)
AUTO_MISSION = custom_mode(MainMode.AUTO, AutoSubMode.MISSION)
AUTO_RTL = custom_mode(MainMode.AUTO, AutoSubMode.RTL)
AUTO_LAND = custom_mode(MainMode.AUTO, AutoSubMode.LAND)


def mode_name(mode: int) -> str:
    """``custom_mode`` -> ``"OFFBOARD"``, ``"AUTO.LOITER"``, ... ; unknown numbers are spelled out.

    Sub modes of non-AUTO main modes (e.g. POSCTL.ORBIT in newer PX4) are shown as a number.
    """
    main, sub = split_custom_mode(mode)
    try:
        main_name = MainMode(main).name
    except ValueError:
        return f"UNKNOWN({main}.{sub})"
    if main == MainMode.AUTO:
        try:
            return f"AUTO.{AutoSubMode(sub).name}"
        except ValueError:
            return f"AUTO.{sub}"
    return main_name if sub == 0 else f"{main_name}.{sub}"


_ALIASES = {"HOLD": "AUTO.LOITER", "LOITER": "AUTO.LOITER", "LAND": "AUTO.LAND",
            "TAKEOFF": "AUTO.TAKEOFF", "RTL": "AUTO.RTL", "MISSION": "AUTO.MISSION",
            "POSITION": "POSCTL", "ALTITUDE": "ALTCTL"}


def parse_mode(name: str) -> int:
    """``"AUTO.LOITER"`` -> ``custom_mode``. Case-insensitive; HOLD/LOITER/LAND/RTL/POSITION too."""
    key = name.strip().upper()
    key = _ALIASES.get(key, key)
    main_name, _, sub_name = key.partition(".")
    try:
        main = MainMode[main_name]
    except KeyError:
        known = ", ".join(m.name for m in MainMode)
        raise ValueError(f"unknown PX4 mode {name!r} (main modes: {known})") from None
    if main == MainMode.AUTO:
        if not sub_name:
            raise ValueError(f"PX4 mode {name!r}: AUTO needs a sub mode, e.g. AUTO.LOITER")
        try:
            return custom_mode(main, AutoSubMode[sub_name])
        except KeyError:
            known = ", ".join(s.name for s in AutoSubMode)
            raise ValueError(f"unknown AUTO sub mode {sub_name!r} (known: {known})") from None
    if sub_name:
        if not sub_name.isdigit():
            raise ValueError(f"PX4 mode {name!r}: only AUTO has named sub modes")
        return custom_mode(main, int(sub_name))
    return custom_mode(main)


def do_set_mode_params(mode: int) -> tuple[float, float, float]:
    """(param1, param2, param3) of ``MAV_CMD_DO_SET_MODE`` for PX4: (base_mode=1, main, sub)."""
    main, sub = split_custom_mode(mode)
    return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)
