"""antx_offboard.vocab against pymavlink, an independent source of the same numbers.

Every MAVLink enum member is compared with pymavlink's generated constant of the same name
(``mavutil.mavlink.<ENUM>_<MEMBER>``), every PX4 mode with mavutil's ``PX4_CUSTOM_*`` constants
and its ``interpret_px4_mode`` decoder. The vocabulary module itself must not import pymavlink.
"""

from __future__ import annotations

import ast
import enum
from pathlib import Path

import pytest
from pymavlink import mavutil

from antx_offboard import vocab
from antx_offboard.vocab import (
    AutoSubMode,
    MainMode,
    MavAutopilot,
    MavCmd,
    MavFrame,
    MavLandedState,
    MavModeFlag,
    MavResult,
    MavSeverity,
    MavState,
    MavType,
    Px4Mode,
)

mav = mavutil.mavlink

MAVLINK_ENUMS = [
    (MavCmd, "MAV_CMD"),
    (MavResult, "MAV_RESULT"),
    (MavSeverity, "MAV_SEVERITY"),
    (MavModeFlag, "MAV_MODE_FLAG"),
    (MavState, "MAV_STATE"),
    (MavType, "MAV_TYPE"),
    (MavAutopilot, "MAV_AUTOPILOT"),
    (MavLandedState, "MAV_LANDED_STATE"),
    (MavFrame, "MAV_FRAME"),
]


@pytest.mark.parametrize(("cls", "prefix"), MAVLINK_ENUMS, ids=[p for _, p in MAVLINK_ENUMS])
def test_mavlink_enums_match_pymavlink(cls: type[enum.IntEnum], prefix: str) -> None:
    for member in cls:
        name = f"{prefix}_{member.name}"
        assert hasattr(mav, name), f"pymavlink has no {name}"
        assert int(member) == getattr(mav, name), name
        # and pymavlink's enum table names that value the same way
        assert mav.enums[prefix][int(member)].name == name


def test_px4_main_and_auto_sub_modes_match_mavutil() -> None:
    for m in MainMode:
        assert int(m) == getattr(mavutil, f"PX4_CUSTOM_MAIN_MODE_{m.name}")
    for s in AutoSubMode:
        assert int(s) == getattr(mavutil, f"PX4_CUSTOM_SUB_MODE_AUTO_{s.name}")


# mavutil.interpret_px4_mode's names for our Px4Mode members (AUTO.READY it does not name)
_MAVUTIL_NAME = {
    "MANUAL": "MANUAL", "ALTCTL": "ALTCTL", "POSCTL": "POSCTL", "ACRO": "ACRO",
    "OFFBOARD": "OFFBOARD", "STABILIZED": "STABILIZED", "AUTO_TAKEOFF": "TAKEOFF",
    "AUTO_LOITER": "LOITER", "AUTO_MISSION": "MISSION", "AUTO_RTL": "RTL", "AUTO_LAND": "LAND",
}


@pytest.mark.parametrize("name", sorted(_MAVUTIL_NAME))
def test_px4_custom_mode_decodes_in_mavutil(name: str) -> None:
    assert mavutil.interpret_px4_mode(0, int(Px4Mode[name])) == _MAVUTIL_NAME[name]


def test_px4_custom_mode_numbers_by_hand() -> None:
    # px4_custom_mode.h: {uint16 reserved; uint8 main; uint8 sub} little-endian
    assert Px4Mode.OFFBOARD == 6 * 65536 == 393216
    assert Px4Mode.AUTO_LOITER == 4 * 65536 + 3 * 16777216 == 50593792
    assert Px4Mode.AUTO_LAND == 4 * 65536 + 6 * 16777216 == 100925440
    assert Px4Mode.AUTO_TAKEOFF == 4 * 65536 + 2 * 16777216 == 33816576
    assert Px4Mode.POSCTL == 3 * 65536 == 196608
    assert vocab.custom_mode(MainMode.STABILIZED) == 458752
    assert vocab.split_custom_mode(50593792) == (4, 3)
    assert (Px4Mode.AUTO_RTL.main, Px4Mode.AUTO_RTL.sub) == (MainMode.AUTO, 5)
    assert Px4Mode.AUTO_RTL.is_auto and not Px4Mode.OFFBOARD.is_auto
    with pytest.raises(ValueError, match="0..255"):
        vocab.custom_mode(256)


def test_mode_names_both_ways() -> None:
    assert vocab.mode_name(50593792) == "AUTO.LOITER"
    assert vocab.mode_name(393216) == "OFFBOARD"
    assert vocab.mode_name(vocab.custom_mode(3, 1)) == "POSCTL.1"
    assert vocab.mode_name(vocab.custom_mode(4, 99)) == "AUTO.99"
    assert vocab.mode_name(0x00630000) == "0x00630000"
    assert vocab.mode_name(None) == "unknown"
    assert Px4Mode.AUTO_LOITER.label == "AUTO.LOITER"
    for m in Px4Mode:
        assert vocab.parse_mode(m.label) is m
        assert vocab.parse_mode(m.name) is m           # AUTO_LOITER spelling too
    assert vocab.parse_mode("auto.loiter") == vocab.parse_mode("HOLD") == 50593792
    assert vocab.parse_mode("position") == 196608
    assert vocab.parse_mode("AUTO.FOLLOW_TARGET") == 4 * 65536 + 8 * 16777216
    assert vocab.parse_mode("POSCTL.1") == 3 * 65536 + 1 * 16777216


@pytest.mark.parametrize("bad", ["", "FLY", "AUTO", "AUTO.NOWHERE", "POSCTL.ORBIT"])
def test_parse_mode_rejects_unknown(bad: str) -> None:
    with pytest.raises(ValueError, match="PX4 mode|sub mode"):
        vocab.parse_mode(bad)


def test_do_set_mode_params_is_px4_layout() -> None:
    # Commander::handle_command: param1 base_mode with CUSTOM_MODE_ENABLED, param2 main, param3 sub
    assert vocab.do_set_mode_params(Px4Mode.OFFBOARD) == (float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                                                          6.0, 0.0)
    assert vocab.do_set_mode_params(Px4Mode.AUTO_LOITER) == (1.0, 4.0, 3.0)


def test_arm_disarm_force_is_px4s_magic_number() -> None:
    # not in pymavlink: PX4 Commander::handle_command, ``cmd.param2 == 21196`` forces (dis)arming
    assert vocab.ARM_DISARM_FORCE == 21196


def test_enum_name_spells_out_unknown_values() -> None:
    assert vocab.enum_name(MavResult, 2) == "DENIED"
    assert vocab.enum_name(MavResult, 77) == "77"


def test_vocab_does_not_import_pymavlink() -> None:
    tree = ast.parse(Path(vocab.__file__).read_text())
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert imported <= {"__future__", "enum"}
