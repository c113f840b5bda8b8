"""PX4 flight modes as they appear on MAVLink: HEARTBEAT.custom_mode and DO_SET_MODE.

PX4 packs its mode into the 32-bit custom_mode as a union of
{uint16 reserved, uint8 main_mode, uint8 sub_mode} (px4_custom_mode.h), so
custom_mode = (main << 16) | (sub << 24); sub modes only mean something
under AUTO (and POSCTL's orbit/slow). base_mode carries
CUSTOM_MODE_ENABLED, SAFETY_ARMED when armed, and per-mode capability flags
exactly as PX4's ``get_mavlink_navigation_mode()`` sets them; ground
stations and MAVSDK read the mode from custom_mode alone, the flags are
there so tools that look at them see what a real PX4 sends.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink


class MainMode(enum.IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8
    SIMPLE = 9
    TERMINATION = 10


class AutoSubMode(enum.IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    RTGS = 7
    FOLLOW_TARGET = 8
    PRECLAND = 9
    VTOL_TAKEOFF = 10


class PosctlSubMode(enum.IntEnum):
    POSCTL = 0
    ORBIT = 1
    SLOW = 2


_MANUAL_INPUT = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_STABILIZE = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
_GUIDED = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
_AUTO_FLAGS = mavlink.MAV_MODE_FLAG_AUTO_ENABLED | _STABILIZE | _GUIDED


@dataclass(frozen=True, eq=False)
class Px4Mode:
    """One PX4 navigation mode: its (main, sub) pair, the name QGroundControl shows, its flags.

    Each mode exists once (the constants below), so equality is identity: the
    commander compares modes every physics step, and a field-by-field ``__eq__``
    was a tenth of a step.
    """

    main: int
    sub: int
    name: str
    flags: int
    mavsdk_name: str
    """MAVSDK's ``FlightMode`` name for it, what ``VehicleTelemetry.flight_mode`` carries."""

    @property
    def custom_mode(self) -> int:
        return encode_custom_mode(self.main, self.sub)

    def base_mode(self, armed: bool) -> int:
        """HEARTBEAT.base_mode for this mode, with the armed bit MAVSDK's ``armed`` reads."""
        armed_flag = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        return mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | self.flags | armed_flag


MANUAL = Px4Mode(MainMode.MANUAL, 0, "Manual", _MANUAL_INPUT | _STABILIZE, "MANUAL")
ALTCTL = Px4Mode(MainMode.ALTCTL, 0, "Altitude", _MANUAL_INPUT | _STABILIZE, "ALTCTL")
POSCTL = Px4Mode(MainMode.POSCTL, 0, "Position", _MANUAL_INPUT | _STABILIZE | _GUIDED, "POSCTL")
ORBIT = Px4Mode(
    MainMode.POSCTL, PosctlSubMode.ORBIT, "Orbit", _MANUAL_INPUT | _STABILIZE | _GUIDED, "POSCTL"
)
ACRO = Px4Mode(MainMode.ACRO, 0, "Acro", _MANUAL_INPUT, "ACRO")
STABILIZED = Px4Mode(MainMode.STABILIZED, 0, "Stabilized", _MANUAL_INPUT | _STABILIZE, "STABILIZED")
OFFBOARD = Px4Mode(MainMode.OFFBOARD, 0, "Offboard", _AUTO_FLAGS, "OFFBOARD")
AUTO_READY = Px4Mode(MainMode.AUTO, AutoSubMode.READY, "Ready", _AUTO_FLAGS, "READY")
AUTO_TAKEOFF = Px4Mode(MainMode.AUTO, AutoSubMode.TAKEOFF, "Takeoff", _AUTO_FLAGS, "TAKEOFF")
AUTO_LOITER = Px4Mode(MainMode.AUTO, AutoSubMode.LOITER, "Hold", _AUTO_FLAGS, "HOLD")
AUTO_MISSION = Px4Mode(MainMode.AUTO, AutoSubMode.MISSION, "Mission", _AUTO_FLAGS, "MISSION")
AUTO_RTL = Px4Mode(MainMode.AUTO, AutoSubMode.RTL, "Return", _AUTO_FLAGS, "RETURN_TO_LAUNCH")
AUTO_LAND = Px4Mode(MainMode.AUTO, AutoSubMode.LAND, "Land", _AUTO_FLAGS, "LAND")
AUTO_FOLLOW_TARGET = Px4Mode(
    MainMode.AUTO, AutoSubMode.FOLLOW_TARGET, "Follow Me", _AUTO_FLAGS, "FOLLOW_ME"
)
AUTO_PRECLAND = Px4Mode(MainMode.AUTO, AutoSubMode.PRECLAND, "Precision Land", _AUTO_FLAGS, "LAND")
"""MAVSDK reports PX4's precision landing as Land (it has no FlightMode of its own)."""

HOLD = AUTO_LOITER
"""PX4 calls AUTO.LOITER "Hold" for multicopters; MAVSDK's offboard.stop() asks for it."""

ALL_MODES: tuple[Px4Mode, ...] = (
    MANUAL,
    ALTCTL,
    POSCTL,
    ORBIT,
    ACRO,
    STABILIZED,
    OFFBOARD,
    AUTO_READY,
    AUTO_TAKEOFF,
    AUTO_LOITER,
    AUTO_MISSION,
    AUTO_RTL,
    AUTO_LAND,
    AUTO_FOLLOW_TARGET,
    AUTO_PRECLAND,
)
_BY_PAIR = {(m.main, m.sub): m for m in ALL_MODES}


def encode_custom_mode(main: int, sub: int = 0) -> int:
    """custom_mode of PX4's union: main mode in byte 2, sub mode in byte 3."""
    if not (0 <= main <= 0xFF and 0 <= sub <= 0xFF):
        raise ValueError(f"PX4 main/sub modes are bytes, got main={main}, sub={sub}")
    return (main << 16) | (sub << 24)


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) from a custom_mode; the reserved low 16 bits are ignored as PX4 does."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def mode_from_custom_mode(custom_mode: int) -> Px4Mode | None:
    """The known mode a custom_mode names, or None (e.g. AUTO with sub mode 0)."""
    return _BY_PAIR.get(decode_custom_mode(custom_mode))


def mode_from_set_mode(base_mode: float, main: float, sub: float) -> Px4Mode | None:
    """The mode MAV_CMD_DO_SET_MODE (param1..3) asks PX4 for, or None if it names none.

    PX4 only honours custom modes: param1 must carry CUSTOM_MODE_ENABLED
    (its armed bit is ignored; MAVSDK's may be stale). A main mode other than
    AUTO/POSCTL with a non-zero sub mode is read as the main mode alone, as
    PX4's commander does.
    """
    if not int(base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return None
    main_i, sub_i = int(main), int(sub)
    if main_i not in (MainMode.AUTO, MainMode.POSCTL):
        sub_i = 0
    return _BY_PAIR.get((main_i, sub_i))


def mode_from_mavsdk_name(name: str) -> Px4Mode | None:
    """The PX4 mode a MAVSDK ``FlightMode`` name stands for ("POSCTL" → Position), or None."""
    return _BY_MAVSDK_NAME.get(name)


_BY_MAVSDK_NAME: dict[str, Px4Mode] = {}
for _mode in reversed(ALL_MODES):  # the first mode of a shared name wins (POSCTL, not ORBIT)
    _BY_MAVSDK_NAME[_mode.mavsdk_name] = _mode
