"""What PX4 does with its flight modes, as the emulator implements it.

The numbers (``custom_mode = main_mode << 16 | sub_mode << 24``, the ``MAV_MODE_FLAG`` bits)
are :mod:`antx_offboard.vocab`'s; a mode here is a :class:`~antx_offboard.vocab.Px4Mode`.
HEARTBEAT base_mode as PX4 encodes it (src/modules/mavlink/streams/HEARTBEAT.hpp):
CUSTOM_MODE_ENABLED always, SAFETY_ARMED when armed, MANUAL_INPUT_ENABLED when the mode uses
sticks, STABILIZE_ENABLED when attitude is controlled, and AUTO|GUIDED|STABILIZE in auto modes.
"""

from __future__ import annotations

from .. import vocab
from ..vocab import MainMode, MavModeFlag, Px4Mode

__all__ = ["EMULATED", "base_mode_flags", "mode_from_custom", "parse_mode"]

#: The PX4 navigation states the emulator implements (AUTO.READY is not one).
EMULATED = frozenset(Px4Mode) - {Px4Mode.AUTO_READY}

_MANUAL_INPUT = frozenset({Px4Mode.MANUAL, Px4Mode.ALTCTL, Px4Mode.POSCTL, Px4Mode.ACRO,
                           Px4Mode.STABILIZED})


def mode_from_custom(main: int, sub: int) -> Px4Mode | None:
    """PX4's DO_SET_MODE mapping (Commander::handle_command): AUTO without sub -> MISSION; the
    sub mode of any other main mode is ignored; None for a mode the emulator does not have."""
    if main == MainMode.AUTO and sub == 0:
        return Px4Mode.AUTO_MISSION
    try:
        mode = Px4Mode(vocab.custom_mode(main, sub if main == MainMode.AUTO else 0))
    except ValueError:
        return None
    return mode if mode in EMULATED else None


def parse_mode(name: str) -> Px4Mode:
    """An emulated mode by name (POSCTL, LOITER/HOLD, LAND, RTL, TAKEOFF, OFFBOARD, AUTO_LAND, ...);
    ValueError if unknown or not emulated."""
    known = ", ".join(sorted(m.label for m in EMULATED))
    try:
        value = vocab.parse_mode(name)
    except ValueError:
        raise ValueError(f"unknown mode {name!r} (known: {known})") from None
    if value not in EMULATED:
        raise ValueError(f"mode {name!r} is not emulated (known: {known})")
    return Px4Mode(value)


def base_mode_flags(mode: Px4Mode, armed: bool, offboard_attitude_controlled: bool) -> int:
    """HEARTBEAT base_mode exactly as PX4 builds it from vehicle_control_mode.

    OFFBOARD: attitude control is on for attitude/velocity/position setpoints (17), off for
    body-rate and actuator setpoints (1).
    """
    flags = MavModeFlag.CUSTOM_MODE_ENABLED
    if armed:
        flags |= MavModeFlag.SAFETY_ARMED
    if mode in _MANUAL_INPUT:
        flags |= MavModeFlag.MANUAL_INPUT_ENABLED
    if mode.is_auto:
        flags |= MavModeFlag.AUTO_ENABLED | MavModeFlag.GUIDED_ENABLED | MavModeFlag.STABILIZE_ENABLED
    elif mode == Px4Mode.OFFBOARD:
        if offboard_attitude_controlled:
            flags |= MavModeFlag.STABILIZE_ENABLED
    elif mode != Px4Mode.ACRO:
        flags |= MavModeFlag.STABILIZE_ENABLED
    return int(flags)
