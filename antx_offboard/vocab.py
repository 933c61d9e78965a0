"""PX4 / MAVLink vocabulary: the numbers on the wire, named once.

Pure and light: no pymavlink here (the core imports this module; only ``link/`` and the
emulator's server import pymavlink). ``tests/test_vocab.py`` checks every value below against
pymavlink's generated ``mavutil.mavlink`` constants and its PX4 mode table, an independent
source.

PX4 flight modes (``src/modules/commander/px4_custom_mode.h``): ``union px4_custom_mode`` is
``{uint16 reserved; uint8 main_mode; uint8 sub_mode}`` over a little-endian ``uint32``, so

    custom_mode = main_mode << 16 | sub_mode << 24

e.g. OFFBOARD = 6 << 16 = 393216, AUTO.LOITER = 4 << 16 | 3 << 24 = 50593792.

PX4's commander reads ``MAV_CMD_DO_SET_MODE`` with the main and sub mode *unpacked*, as param2
and param3 (``uint8_t custom_main_mode = (uint8_t)cmd.param2``), param1 = base_mode carrying
``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``: :func:`do_set_mode_params` produces that layout.
"""

from __future__ import annotations

import enum

__all__ = [
    "ARM_DISARM_FORCE",
    "AutoSubMode",
    "MainMode",
    "MavAutopilot",
    "MavCmd",
    "MavFrame",
    "MavLandedState",
    "MavModeFlag",
    "MavResult",
    "MavSeverity",
    "MavState",
    "MavType",
    "Px4Mode",
    "custom_mode",
    "do_set_mode_params",
    "enum_name",
    "mode_name",
    "parse_mode",
    "split_custom_mode",
]


# --------------------------------------------------------------------------- MAVLink common


class MavCmd(enum.IntEnum):
    """``MAV_CMD``: the commands this project sends or the emulator answers."""

    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_SET_MODE = 176
    COMPONENT_ARM_DISARM = 400
    GET_MESSAGE_INTERVAL = 510
    SET_MESSAGE_INTERVAL = 511
    REQUEST_MESSAGE = 512
    REQUEST_AUTOPILOT_CAPABILITIES = 520


#: ``MAV_CMD_COMPONENT_ARM_DISARM`` param2 that forces arming/disarming (PX4 commander
#: ``Commander::handle_command``, also ArduPilot); not a MAVLink enum, a magic number by design.
ARM_DISARM_FORCE = 21196


class MavResult(enum.IntEnum):
    """``MAV_RESULT`` of a COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    COMMAND_LONG_ONLY = 7
    COMMAND_INT_ONLY = 8


class MavSeverity(enum.IntEnum):
    """``MAV_SEVERITY`` of a STATUSTEXT (RFC-5424 levels: lower is more severe)."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class MavModeFlag(enum.IntFlag):
    """``MAV_MODE_FLAG``: the bits of HEARTBEAT ``base_mode``."""

    CUSTOM_MODE_ENABLED = 1
    TEST_ENABLED = 2
    AUTO_ENABLED = 4
    GUIDED_ENABLED = 8
    STABILIZE_ENABLED = 16
    HIL_ENABLED = 32
    MANUAL_INPUT_ENABLED = 64
    SAFETY_ARMED = 128


class MavState(enum.IntEnum):
    """``MAV_STATE``: HEARTBEAT ``system_status``."""

    UNINIT = 0
    BOOT = 1
    CALIBRATING = 2
    STANDBY = 3
    ACTIVE = 4
    CRITICAL = 5
    EMERGENCY = 6
    POWEROFF = 7
    FLIGHT_TERMINATION = 8


class MavType(enum.IntEnum):
    """``MAV_TYPE`` (HEARTBEAT ``type``), the ones we meet."""

    GENERIC = 0
    QUADROTOR = 2
    GCS = 6
    HEXAROTOR = 13
    OCTOROTOR = 14
    ONBOARD_CONTROLLER = 18


class MavAutopilot(enum.IntEnum):
    """``MAV_AUTOPILOT`` (HEARTBEAT ``autopilot``), the ones we meet."""

    GENERIC = 0
    ARDUPILOTMEGA = 3
    INVALID = 8
    PX4 = 12


class MavLandedState(enum.IntEnum):
    """``MAV_LANDED_STATE`` of EXTENDED_SYS_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class MavFrame(enum.IntEnum):
    """``MAV_FRAME`` of SET_POSITION_TARGET_LOCAL_NED, the ones we send."""

    LOCAL_NED = 1
    BODY_NED = 8


def enum_name(enum_cls: type[enum.IntEnum], value: int) -> str:
    """``MavResult, 2`` -> ``"DENIED"``; a number the enum does not know is spelled out."""
    try:
        return enum_cls(value).name
    except ValueError:
        return str(value)


# --------------------------------------------------------------------------- PX4 modes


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
    RTGS = 7  # legacy (reserved in newer PX4)
    FOLLOW_TARGET = 8


def custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT/SET_MODE ``custom_mode`` of a PX4 (main, sub) pair; ValueError outside 0..255."""
    if not 0 <= int(main) <= 255 or not 0 <= int(sub) <= 255:
        raise ValueError(f"PX4 main/sub mode must be 0..255, got {main}/{sub}")
    return (int(main) << 16) | (int(sub) << 24)


def split_custom_mode(mode: int) -> tuple[int, int]:
    """``custom_mode`` -> (main_mode, sub_mode)."""
    return (int(mode) >> 16) & 0xFF, (int(mode) >> 24) & 0xFF


class Px4Mode(enum.IntEnum):
    """The PX4 modes we set, expect or emulate; the value is the HEARTBEAT ``custom_mode``."""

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

    @property
    def main(self) -> MainMode:
        return MainMode(split_custom_mode(self)[0])

    @property
    def sub(self) -> int:
        return split_custom_mode(self)[1]

    @property
    def is_auto(self) -> bool:
        return self.main == MainMode.AUTO

    @property
    def label(self) -> str:
        """The name the CLI and the logs use: ``"AUTO.LOITER"``, ``"OFFBOARD"``."""
        return mode_name(self)


def mode_name(mode: int | None) -> str:
    """``custom_mode`` -> ``"OFFBOARD"``, ``"AUTO.LOITER"``, ...; None -> ``"unknown"``.

    Sub modes of non-AUTO main modes (e.g. POSCTL.ORBIT in newer PX4) are shown as a number, an
    unknown AUTO sub mode as ``AUTO.<n>``, an unknown main mode as the hex ``custom_mode``.
    """
    if mode is None:
        return "unknown"
    main, sub = split_custom_mode(mode)
    try:
        main_name = MainMode(main).name
    except ValueError:
        return f"0x{int(mode):08x}"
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
    """``"AUTO.LOITER"`` -> ``custom_mode`` (a :class:`Px4Mode` when it is one).

    Case-insensitive; ``AUTO_LOITER`` as well as ``AUTO.LOITER``; the short names HOLD/LOITER,
    LAND, TAKEOFF, RTL, MISSION, POSITION, ALTITUDE; ``POSCTL.1`` for a numbered sub mode.
    ValueError naming the known modes otherwise.
    """
    key = name.strip().upper()
    key = _ALIASES.get(key, key)
    main_name, dot, sub_name = key.partition(".")
    if not dot:
        main_name, _, sub_name = key.partition("_")
    try:
        main = MainMode[main_name]
    except KeyError:
        known = ", ".join(m.name for m in MainMode)
        raise ValueError(f"unknown PX4 mode {name!r} (main modes: {known})") from None
    if main == MainMode.AUTO:
        if not sub_name:
            raise ValueError(f"PX4 mode {name!r}: AUTO needs a sub mode, e.g. AUTO.LOITER")
        try:
            value = custom_mode(main, AutoSubMode[sub_name])
        except KeyError:
            known = ", ".join(s.name for s in AutoSubMode)
            raise ValueError(f"unknown AUTO sub mode {sub_name!r} (known: {known})") from None
    elif sub_name:
        if not sub_name.isdigit():
            raise ValueError(f"PX4 mode {name!r}: only AUTO has named sub modes")
        value = custom_mode(main, int(sub_name))
    else:
        value = custom_mode(main)
    try:
        return Px4Mode(value)
    except ValueError:
        return value


def do_set_mode_params(mode: int) -> tuple[float, float, float]:
    """(param1, param2, param3) of ``MAV_CMD_DO_SET_MODE`` for PX4: (base_mode, main, sub)."""
    main, sub = split_custom_mode(mode)
    return float(MavModeFlag.CUSTOM_MODE_ENABLED), float(main), float(sub)
