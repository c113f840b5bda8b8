"""World-up/FLU ↔ PX4's NED/FRD, at the MAVLink boundary and nowhere else.

Inside coopland the world frame is x east, y north, z up (ENU) and the body
frame is FLU; PX4 and MAVSDK use NED and FRD. For Z-Y-X Euler angles the two
conventions relate by: roll unchanged, pitch negated (FLU pitch > 0 is nose
down, FRD pitch > 0 nose up), yaw_enu = π/2 − yaw_ned. The emulated PX4 in
``emulator`` converts with its own code on purpose: a sign error here then
shows up as a vehicle flying the wrong way instead of cancelling out.
"""

from __future__ import annotations

import math

from companion.messages import Vec3


def wrap_pi(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def enu_from_ned(north: float, east: float, down: float) -> Vec3:
    return (east, north, -down)


def ned_from_enu(x_east: float, y_north: float, z_up: float) -> Vec3:
    return (y_north, x_east, -z_up)


def yaw_enu_from_ned(yaw_ned_rad: float) -> float:
    return wrap_pi(math.pi / 2.0 - yaw_ned_rad)


def yaw_ned_from_enu(yaw_enu_rad: float) -> float:
    return wrap_pi(math.pi / 2.0 - yaw_enu_rad)


def flu_attitude_from_frd(roll_rad: float, pitch_rad: float, yaw_ned_rad: float) -> Vec3:
    """(roll, pitch, yaw) in coopland's FLU/ENU convention from PX4's FRD/NED Euler angles."""
    return (roll_rad, -pitch_rad, yaw_enu_from_ned(yaw_ned_rad))


def frd_attitude_from_flu(roll_rad: float, pitch_rad: float, yaw_enu_rad: float) -> Vec3:
    """PX4's FRD/NED Euler angles from coopland's FLU/ENU ones."""
    return (roll_rad, -pitch_rad, yaw_ned_from_enu(yaw_enu_rad))
