"""PX4 custom modes encode the way PX4 does, checked against pymavlink's own PX4 tables."""

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from emulator import px4_modes


def heartbeat_through_the_wire(mode, armed):
    """A HEARTBEAT packed and parsed by pymavlink, as a ground station would receive it."""
    sender = mavlink.MAVLink(None, 1, 1)
    msg = sender.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR,
        mavlink.MAV_AUTOPILOT_PX4,
        mode.base_mode(armed),
        mode.custom_mode,
        mavlink.MAV_STATE_STANDBY,
    )
    receiver = mavlink.MAVLink(None, 255, 0)
    (parsed,) = receiver.parse_buffer(msg.pack(sender))
    return parsed


@pytest.mark.parametrize(
    ("mode", "pymavlink_name"),
    [
        (px4_modes.MANUAL, "MANUAL"),
        (px4_modes.ALTCTL, "ALTCTL"),
        (px4_modes.POSCTL, "POSCTL"),
        (px4_modes.ACRO, "ACRO"),
        (px4_modes.STABILIZED, "STABILIZED"),
        (px4_modes.OFFBOARD, "OFFBOARD"),
        (px4_modes.AUTO_TAKEOFF, "TAKEOFF"),
        (px4_modes.AUTO_LOITER, "LOITER"),
        (px4_modes.AUTO_MISSION, "MISSION"),
        (px4_modes.AUTO_RTL, "RTL"),
        (px4_modes.AUTO_LAND, "LAND"),
        (px4_modes.AUTO_FOLLOW_TARGET, "FOLLOWME"),
    ],
)
def test_pymavlink_names_the_heartbeat_mode_as_px4(mode, pymavlink_name):
    for armed in (False, True):
        heartbeat = heartbeat_through_the_wire(mode, armed)
        assert mavutil.mode_string_v10(heartbeat) == pymavlink_name
        assert bool(heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED) is armed
        assert heartbeat.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def test_main_and_sub_modes_agree_with_pymavlink_px4_map():
    ours = {
        "MANUAL": px4_modes.MANUAL,
        "STABILIZED": px4_modes.STABILIZED,
        "ACRO": px4_modes.ACRO,
        "ALTCTL": px4_modes.ALTCTL,
        "POSCTL": px4_modes.POSCTL,
        "LOITER": px4_modes.AUTO_LOITER,
        "MISSION": px4_modes.AUTO_MISSION,
        "RTL": px4_modes.AUTO_RTL,
        "LAND": px4_modes.AUTO_LAND,
        "FOLLOWME": px4_modes.AUTO_FOLLOW_TARGET,
        "OFFBOARD": px4_modes.OFFBOARD,
        "TAKEOFF": px4_modes.AUTO_TAKEOFF,
    }
    for name, (base, main, sub) in mavutil.px4_map.items():
        if name not in ours:
            continue
        mode = ours[name]
        assert (mode.main, mode.sub) == (main, sub), name
        if name != "POSCTL":
            # PX4's get_mavlink_navigation_mode() adds GUIDED for POSCTL; pymavlink does not.
            assert mode.base_mode(armed=False) == base, name


def test_custom_mode_packs_main_in_byte_two_and_sub_in_byte_three():
    assert px4_modes.OFFBOARD.custom_mode == 6 << 16 == 393216
    assert px4_modes.HOLD.custom_mode == (4 << 16) | (3 << 24) == 50593792
    assert px4_modes.AUTO_LAND.custom_mode == (4 << 16) | (6 << 24)
    assert px4_modes.AUTO_TAKEOFF.custom_mode == (4 << 16) | (2 << 24)
    assert px4_modes.POSCTL.custom_mode == 3 << 16
    for mode in px4_modes.ALL_MODES:
        assert px4_modes.decode_custom_mode(mode.custom_mode) == (mode.main, mode.sub)
        assert px4_modes.mode_from_custom_mode(mode.custom_mode) == mode
        # PX4's reserved low 16 bits do not change the mode.
        assert px4_modes.mode_from_custom_mode(mode.custom_mode | 0xBEEF) == mode
    assert px4_modes.mode_from_custom_mode(4 << 16) is None  # AUTO without a sub mode
    with pytest.raises(ValueError):
        px4_modes.encode_custom_mode(256, 0)


def test_do_set_mode_reads_custom_modes_only_and_ignores_the_armed_bit():
    custom = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    stale_armed = custom + mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    # What MAVSDK sends for offboard.start() and offboard.stop().
    assert px4_modes.mode_from_set_mode(stale_armed, 6.0, 0.0) == px4_modes.OFFBOARD
    assert px4_modes.mode_from_set_mode(custom, 4.0, 3.0) == px4_modes.HOLD
    assert px4_modes.mode_from_set_mode(custom, 4.0, 6.0) == px4_modes.AUTO_LAND
    assert px4_modes.mode_from_set_mode(custom, 6.0, 3.0) == px4_modes.OFFBOARD
    assert px4_modes.mode_from_set_mode(0.0, 6.0, 0.0) is None
    assert px4_modes.mode_from_set_mode(custom, 4.0, 0.0) is None
    assert px4_modes.mode_from_set_mode(custom, 42.0, 0.0) is None
