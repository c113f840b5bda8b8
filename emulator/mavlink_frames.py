"""Frame conversions at the MAVLink boundary, and nowhere else.

Inside the project the world frame is x east, y north, z up (ENU) and the
body frame is x forward, y left, z up (FLU); yaw is measured from world x
(east) counter-clockwise. MAVLink and PX4 use NED for the world and FRD for
the body, yaw from north clockwise, and MAVSDK's attitude quaternion is
q = [w, x, y, z] of the NED←FRD rotation built from ZYX (yaw, pitch, roll)
Euler angles. Both attitude conventions are the same ZYX product
R = Rz(ψ)·Ry(θ)·Rx(φ), so the conversion can be done on the Euler angles:

    R_ned_frd = P · R_enu_flu · F,  P = [[0,1,0],[1,0,0],[0,0,−1]],  F = diag(1,−1,−1)

which, expanded, gives roll_ned = roll_flu (both about the forward axis,
"left side up" is positive in both), pitch_ned = −pitch_flu (FLU's +pitch
about the left axis is nose *down*, FRD's about the right axis nose *up*)
and yaw_ned = π/2 − yaw_enu. Body rates map as (p, q, r)_frd =
(p, −q, −r)_flu. ``tests/test_mavlink_frames.py`` checks each of these
against the rotation matrices themselves and against pymavlink's own
quaternion code, not against these formulas.

Geodetic positions use a flat-earth (local tangent plane) approximation
around a configurable origin, with the WGS-84 meridian and prime-vertical
radii of curvature at the origin's latitude. Over the few hundred metres a
scenario spans the error is millimetres; it is not meant for kilometres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec3 = tuple[float, float, float]
Quaternion = tuple[float, float, float, float]

_WGS84_A_M = 6378137.0
_WGS84_E2 = 6.69437999014e-3
_INT16_MAX = 32767
_CDEG_PER_TURN = 36000


def _wrap_pi(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def ned_from_world(vector: Vec3) -> Vec3:
    """World ENU (east, north, up) → NED; the same map serves positions and velocities."""
    east, north, up = vector
    return (north, east, -up)


def world_from_ned(vector: Vec3) -> Vec3:
    """NED → world ENU; the map is its own inverse up to the order of the axes."""
    north, east, down = vector
    return (east, north, -down)


def frd_from_flu(vector: Vec3) -> Vec3:
    """Body FLU → FRD (also body rates): y and z change sign."""
    x, y, z = vector
    return (x, -y, -z)


def flu_from_frd(vector: Vec3) -> Vec3:
    """Body FRD → FLU (also body rates): y and z change sign."""
    x, y, z = vector
    return (x, -y, -z)


def yaw_ned_from_world(yaw_world_rad: float) -> float:
    """Heading from north clockwise, in [−π, π), from yaw about up measured from east."""
    return _wrap_pi(math.pi / 2.0 - yaw_world_rad)


def yaw_world_from_ned(yaw_ned_rad: float) -> float:
    """Yaw from east counter-clockwise, in [−π, π), from a NED heading."""
    return _wrap_pi(math.pi / 2.0 - yaw_ned_rad)


def euler_ned_from_world(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Vec3:
    """FLU/ENU ZYX Euler angles → FRD/NED ZYX Euler angles (roll, pitch, yaw)."""
    return (roll_rad, -pitch_rad, yaw_ned_from_world(yaw_rad))


def euler_world_from_ned(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Vec3:
    """FRD/NED ZYX Euler angles → FLU/ENU ZYX Euler angles (roll, pitch, yaw)."""
    return (roll_rad, -pitch_rad, yaw_world_from_ned(yaw_rad))


def quaternion_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quaternion:
    """[w, x, y, z] of Rz(yaw)·Ry(pitch)·Rx(roll), the ZYX product MAVSDK and PX4 use."""
    cr, sr = math.cos(roll_rad / 2.0), math.sin(roll_rad / 2.0)
    cp, sp = math.cos(pitch_rad / 2.0), math.sin(pitch_rad / 2.0)
    cy, sy = math.cos(yaw_rad / 2.0), math.sin(yaw_rad / 2.0)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quaternion(q: Quaternion) -> Vec3:
    """ZYX (roll, pitch, yaw) of a unit quaternion [w, x, y, z].

    The asin argument is clamped so rounding at ±90° pitch cannot produce NaN.
    """
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll, pitch, yaw)


def normalised_quaternion(q: Quaternion, tolerance: float = 0.1) -> Quaternion | None:
    """``q`` scaled to unit length, or None if it is not a rotation at all.

    Senders round their quaternions (float32 on the wire), so a norm near 1 is
    accepted and fixed; NaN, infinities and norms far from 1 (MAVSDK sends
    [0, 0, 0, 0] when the attitude is to be ignored) are refused rather than
    guessed at.
    """
    if not all(math.isfinite(c) for c in q):
        return None
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > tolerance:
        return None
    w, x, y, z = (c / norm for c in q)
    return (w, x, y, z)


def quaternion_ned_from_world(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quaternion:
    """The NED←FRD quaternion MAVLink carries for a FLU/ENU attitude."""
    return quaternion_from_euler(*euler_ned_from_world(roll_rad, pitch_rad, yaw_rad))


def world_euler_from_quaternion_ned(q: Quaternion) -> Vec3:
    """FLU/ENU (roll, pitch, yaw) of a NED←FRD quaternion as received (e.g. SET_ATTITUDE_TARGET)."""
    return euler_world_from_ned(*euler_from_quaternion(q))


@dataclass(frozen=True)
class GeodeticOrigin:
    """Where the world frame's origin is on the earth; defaults to PX4 SITL's home (Zürich)."""

    latitude_deg: float = 47.397742
    longitude_deg: float = 8.545594
    altitude_amsl_m: float = 488.0

    def _radii_m(self) -> tuple[float, float]:
        """Meridian and prime-vertical radii of curvature at the origin's latitude."""
        s = math.sin(math.radians(self.latitude_deg))
        w2 = 1.0 - _WGS84_E2 * s * s
        return _WGS84_A_M * (1.0 - _WGS84_E2) / w2**1.5, _WGS84_A_M / math.sqrt(w2)

    def geodetic_from_world(self, position_m: Vec3) -> Vec3:
        """(latitude_deg, longitude_deg, altitude_amsl_m) of a world ENU position."""
        meridian, prime = self._radii_m()
        east, north, up = position_m
        lat = self.latitude_deg + math.degrees(north / meridian)
        lon = self.longitude_deg + math.degrees(
            east / (prime * math.cos(math.radians(self.latitude_deg)))
        )
        return (lat, lon, self.altitude_amsl_m + up)

    def world_from_geodetic(self, latitude_deg: float, longitude_deg: float, alt_m: float) -> Vec3:
        """World ENU position of a geodetic one; inverse of ``geodetic_from_world``."""
        meridian, prime = self._radii_m()
        north = math.radians(latitude_deg - self.latitude_deg) * meridian
        east = (
            math.radians(longitude_deg - self.longitude_deg)
            * prime
            * math.cos(math.radians(self.latitude_deg))
        )
        return (east, north, alt_m - self.altitude_amsl_m)


@dataclass(frozen=True)
class GlobalPositionFields:
    """GLOBAL_POSITION_INT's integer fields, in the units the message defines."""

    lat_e7: int
    lon_e7: int
    alt_mm: int
    relative_alt_mm: int
    vx_cmps: int
    vy_cmps: int
    vz_cmps: int
    hdg_cdeg: int


def _cm_int16(speed_mps: float) -> int:
    return max(-_INT16_MAX, min(_INT16_MAX, round(speed_mps * 100.0)))


def global_position_fields(
    origin: GeodeticOrigin,
    position_m: Vec3,
    velocity_mps: Vec3,
    yaw_rad: float,
    home_z_m: float,
) -> GlobalPositionFields:
    """GLOBAL_POSITION_INT for a world state; ``home_z_m`` is home's world height.

    MAVSDK takes its ``velocity_ned`` from vx/vy/vz here, so they are the NED
    velocity in cm/s (int16, clamped); hdg is the NED heading in centidegrees
    in [0, 36000).
    """
    lat, lon, alt = origin.geodetic_from_world(position_m)
    north, east, down = ned_from_world(velocity_mps)
    hdg = round(math.degrees(yaw_ned_from_world(yaw_rad)) * 100.0) % _CDEG_PER_TURN
    return GlobalPositionFields(
        lat_e7=round(lat * 1e7),
        lon_e7=round(lon * 1e7),
        alt_mm=round(alt * 1000.0),
        relative_alt_mm=round((position_m[2] - home_z_m) * 1000.0),
        vx_cmps=_cm_int16(north),
        vy_cmps=_cm_int16(east),
        vz_cmps=_cm_int16(down),
        hdg_cdeg=hdg,
    )
