"""SET_POSITION_TARGET_LOCAL_NED / GLOBAL_INT → a trajectory setpoint, as PX4 reads them.

PX4's ``mavlink_receiver`` takes each component the type_mask does not
ignore (bits: 1/2/4 x/y/z, 8/16/32 vx/vy/vz, 64/128/256 ax/ay/az, 512
force — not supported, 1024 yaw, 2048 yaw rate) into a trajectory setpoint
where the rest stay NaN. Frames: LOCAL_NED; LOCAL_OFFSET_NED (position
relative to the vehicle); BODY_NED and BODY_OFFSET_NED (vectors in the
heading frame, positions relative to the vehicle — MAVSDK's
``set_velocity_body`` sends BODY_NED); the global frames give latitude,
longitude (1e7) and altitude AMSL, above home or above the terrain (here:
the ground under home). Converted here, once, to the project's world frame.
"""

from __future__ import annotations

import math

from emulator.mavlink_frames import GeodeticOrigin, world_from_ned
from emulator.px4.position_control import NAN, TrajectorySetpoint
from emulator.px4.world import Vec3

X_IGNORE, Y_IGNORE, Z_IGNORE = 1, 2, 4
VX_IGNORE, VY_IGNORE, VZ_IGNORE = 8, 16, 32
AX_IGNORE, AY_IGNORE, AZ_IGNORE = 64, 128, 256
FORCE_SET, YAW_IGNORE, YAW_RATE_IGNORE = 512, 1024, 2048

FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED = 1, 7
FRAME_BODY_NED, FRAME_BODY_OFFSET_NED = 8, 9
FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL_TERRAIN_ALT_INT = 5, 6, 11
LOCAL_FRAMES = (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)
GLOBAL_FRAMES = (FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL_TERRAIN_ALT_INT)


def _picked(values: Vec3, mask: int, ignore_bits: tuple[int, int, int]) -> Vec3:
    x, y, z = values
    bx, by, bz = ignore_bits
    return (
        NAN if mask & bx else x,
        NAN if mask & by else y,
        NAN if mask & bz else z,
    )


def _world_vector(ned: Vec3, frame: int, yaw_world_rad: float) -> Vec3:
    """A NED (or heading-frame FRD) vector in the world frame; NaN stays NaN."""
    if frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED):
        forward, right, down = ned
        c, s = math.cos(yaw_world_rad), math.sin(yaw_world_rad)
        fwd = 0.0 if forward != forward else forward
        rgt = 0.0 if right != right else right
        east, north = c * fwd + s * rgt, s * fwd - c * rgt
        if forward != forward and right != right:
            east = north = NAN
        return (east, north, NAN if down != down else -down)
    return world_from_ned(ned)


def local_target(
    frame: int,
    mask: int,
    position_ned: Vec3,
    velocity_ned: Vec3,
    accel_ned: Vec3,
    yaw_ned_rad: float,
    yaw_rate_ned_radps: float,
    vehicle_position_m: Vec3,
    vehicle_yaw_rad: float,
    local_origin_m: Vec3,
) -> tuple[TrajectorySetpoint, float] | None:
    """(setpoint, world yaw rate) of a LOCAL_NED-family message, or None if PX4 would drop it."""
    if frame not in LOCAL_FRAMES or mask & FORCE_SET:
        return None
    p = _world_vector(
        _picked(position_ned, mask, (X_IGNORE, Y_IGNORE, Z_IGNORE)), frame, vehicle_yaw_rad
    )
    if frame == FRAME_LOCAL_NED:
        p = (p[0] + local_origin_m[0], p[1] + local_origin_m[1], p[2] + local_origin_m[2])
    else:  # offsets from where the vehicle is
        vx, vy, vz = vehicle_position_m
        p = (p[0] + vx, p[1] + vy, p[2] + vz)
    v = _world_vector(
        _picked(velocity_ned, mask, (VX_IGNORE, VY_IGNORE, VZ_IGNORE)), frame, vehicle_yaw_rad
    )
    a = _world_vector(
        _picked(accel_ned, mask, (AX_IGNORE, AY_IGNORE, AZ_IGNORE)), frame, vehicle_yaw_rad
    )
    return _setpoint(p, v, a, mask, yaw_ned_rad, yaw_rate_ned_radps)


def global_target(
    frame: int,
    mask: int,
    lat_e7: int,
    lon_e7: int,
    alt_m: float,
    velocity_ned: Vec3,
    accel_ned: Vec3,
    yaw_ned_rad: float,
    yaw_rate_ned_radps: float,
    origin: GeodeticOrigin,
    home_m: Vec3,
) -> tuple[TrajectorySetpoint, float] | None:
    """(setpoint, world yaw rate) of a GLOBAL_INT message, or None if PX4 would drop it."""
    if frame not in GLOBAL_FRAMES or mask & FORCE_SET:
        return None
    relative = frame != FRAME_GLOBAL_INT  # above home (terrain: the ground under home)
    amsl = origin.altitude_amsl_m + home_m[2] + alt_m if relative else alt_m
    x, y, z = origin.world_from_geodetic(lat_e7 * 1e-7, lon_e7 * 1e-7, amsl)
    p = _picked((x, y, z), mask, (X_IGNORE, Y_IGNORE, Z_IGNORE))
    v = world_from_ned(_picked(velocity_ned, mask, (VX_IGNORE, VY_IGNORE, VZ_IGNORE)))
    a = world_from_ned(_picked(accel_ned, mask, (AX_IGNORE, AY_IGNORE, AZ_IGNORE)))
    return _setpoint(p, v, a, mask, yaw_ned_rad, yaw_rate_ned_radps)


def _setpoint(
    p: Vec3, v: Vec3, a: Vec3, mask: int, yaw_ned_rad: float, yaw_rate_ned_radps: float
) -> tuple[TrajectorySetpoint, float] | None:
    values = (*p, *v, *a, yaw_ned_rad, yaw_rate_ned_radps)
    if any(math.isinf(value) for value in values):
        return None
    yaw = NAN if mask & YAW_IGNORE or yaw_ned_rad != yaw_ned_rad else math.pi / 2 - yaw_ned_rad
    if yaw == yaw:
        yaw = (yaw + math.pi) % (2.0 * math.pi) - math.pi
    rate = NAN if mask & YAW_RATE_IGNORE else -yaw_rate_ned_radps  # NED yaw rate is clockwise
    sp = TrajectorySetpoint(*p, *v, *a, yaw_rad=yaw)
    return sp, rate
