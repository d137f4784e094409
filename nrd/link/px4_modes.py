"""PX4 flight modes on MAVLink: custom_mode encoding, names, HEARTBEAT flags.

PX4 (px4_custom_mode.h, documented in PX4's MAVLink docs): HEARTBEAT.custom_mode
= main_mode << 16 | sub_mode << 24; OFFBOARD is main 6 (custom_mode 393216),
AUTO.LOITER is main 4 sub 3 (0x03040000).  MAV_CMD_DO_SET_MODE (176) takes
param1 = 1 (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), param2 = main, param3 = sub.
Shared by the daemon (which reads and requests modes) and sitl_mock (which reports them).
"""

from __future__ import annotations

from enum import IntEnum

__all__ = [
    "MainMode",
    "AutoSubMode",
    "custom_mode",
    "decode_custom_mode",
    "mode_name",
    "MODE_BY_NAME",
    "BASE_MODE_CUSTOM",
    "BASE_MODE_ARMED",
]

#: HEARTBEAT.base_mode flags (MAV_MODE_FLAG)
BASE_MODE_CUSTOM = 1
BASE_MODE_AUTO = 4
BASE_MODE_GUIDED = 8
BASE_MODE_STABILIZE = 16
BASE_MODE_MANUAL = 64
BASE_MODE_ARMED = 128


class MainMode(IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class AutoSubMode(IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


def custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode for a PX4 main/sub mode."""
    return (int(main) << 16) | (int(sub) << 24)


def decode_custom_mode(value: int) -> tuple[int, int]:
    """(main, sub) of a HEARTBEAT.custom_mode."""
    return (int(value) >> 16) & 0xFF, (int(value) >> 24) & 0xFF


def mode_name(main: int, sub: int = 0) -> str:
    """'OFFBOARD', 'AUTO.LOITER', ...; unknown values as 'MODE(main.sub)'."""
    try:
        m = MainMode(main)
    except ValueError:
        return f"MODE({main}.{sub})"
    if m is MainMode.AUTO:
        try:
            return f"AUTO.{AutoSubMode(sub).name}"
        except ValueError:
            return f"AUTO.SUB{sub}"
    return m.name


#: name -> (main, sub) for every mode sitl_mock implements and nrd may request
MODE_BY_NAME: dict[str, tuple[int, int]] = {
    "MANUAL": (MainMode.MANUAL, 0),
    "ALTCTL": (MainMode.ALTCTL, 0),
    "POSCTL": (MainMode.POSCTL, 0),
    "ACRO": (MainMode.ACRO, 0),
    "OFFBOARD": (MainMode.OFFBOARD, 0),
    "STABILIZED": (MainMode.STABILIZED, 0),
    "AUTO.TAKEOFF": (MainMode.AUTO, AutoSubMode.TAKEOFF),
    "AUTO.LOITER": (MainMode.AUTO, AutoSubMode.LOITER),
    "AUTO.MISSION": (MainMode.AUTO, AutoSubMode.MISSION),
    "AUTO.RTL": (MainMode.AUTO, AutoSubMode.RTL),
    "AUTO.LAND": (MainMode.AUTO, AutoSubMode.LAND),
}
