"""The NED/FRD ↔ ENU/FLU conversions agree with the rotations themselves and with pymavlink.

References are independent of the code under test: rotation matrices built
here from first principles, pymavlink's own quaternion class (the same ZYX
convention MAVSDK's ``to_quaternion_from_euler_angle`` implements), and
pymavlink's spherical-earth ``gps_offset``.
"""

import math

import numpy as np
import pytest
from pymavlink import mavextra
from pymavlink.quaternion import QuaternionBase as PymavlinkQuaternion

from emulator.mavlink_frames import (
    GeodeticOrigin,
    euler_from_quaternion,
    euler_ned_from_world,
    euler_world_from_ned,
    flu_from_frd,
    frd_from_flu,
    global_position_fields,
    ned_from_world,
    normalised_quaternion,
    quaternion_from_euler,
    quaternion_ned_from_world,
    world_euler_from_quaternion_ned,
    world_from_ned,
    yaw_ned_from_world,
    yaw_world_from_ned,
)

# ENU → NED for world vectors, FRD → FLU for body vectors.
P = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
F = np.diag([1.0, -1.0, -1.0])


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def zyx(roll, pitch, yaw):
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def random_attitudes(n=200, max_tilt=1.4):
    rng = np.random.default_rng(7)
    for _ in range(n):
        yield (
            rng.uniform(-max_tilt, max_tilt),
            rng.uniform(-max_tilt, max_tilt),
            rng.uniform(-math.pi, math.pi),
        )


def angles_close(a, b, tol=1e-9):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi) < tol


def test_world_axes_map_to_ned_axes():
    assert ned_from_world((1.0, 0.0, 0.0)) == (0.0, 1.0, 0.0)  # east
    assert ned_from_world((0.0, 1.0, 0.0)) == (1.0, 0.0, 0.0)  # north
    assert ned_from_world((0.0, 0.0, 1.0)) == (0.0, 0.0, -1.0)  # up is −down
    v = (1.5, -2.5, 3.5)
    assert world_from_ned(ned_from_world(v)) == v
    assert np.allclose(P @ np.array(v), ned_from_world(v))


def test_body_vectors_and_rates_flip_y_and_z():
    assert frd_from_flu((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)
    assert flu_from_frd(frd_from_flu((0.1, -0.2, 0.3))) == (0.1, -0.2, 0.3)


@pytest.mark.parametrize(
    ("yaw_world_deg", "yaw_ned_deg"),
    [(0.0, 90.0), (90.0, 0.0), (180.0, -90.0), (-90.0, -180.0), (45.0, 45.0), (135.0, -45.0)],
)
def test_yaw_east_ccw_is_ninety_minus_yaw_north_cw(yaw_world_deg, yaw_ned_deg):
    got = math.degrees(yaw_ned_from_world(math.radians(yaw_world_deg)))
    assert angles_close(math.radians(got), math.radians(yaw_ned_deg))
    back = yaw_world_from_ned(math.radians(yaw_ned_deg))
    assert angles_close(back, math.radians(yaw_world_deg))


def test_euler_conversion_is_the_rotation_change_of_frames():
    """R_ned_frd = P · R_enu_flu · F, checked on the matrices for random attitudes."""
    for roll, pitch, yaw in random_attitudes():
        expected = P @ zyx(roll, pitch, yaw) @ F
        assert np.allclose(zyx(*euler_ned_from_world(roll, pitch, yaw)), expected, atol=1e-12)
        back = euler_world_from_ned(*euler_ned_from_world(roll, pitch, yaw))
        assert np.allclose(zyx(*back), zyx(roll, pitch, yaw), atol=1e-12)


def test_quaternion_matches_pymavlink_zyx_convention():
    for roll, pitch, yaw in random_attitudes():
        ours = quaternion_from_euler(roll, pitch, yaw)
        reference = PymavlinkQuaternion([roll, pitch, yaw]).q
        # q and −q are the same rotation; pymavlink keeps w ≥ 0 like ours for |angles| < π.
        sign = 1.0 if np.dot(ours, reference) >= 0 else -1.0
        assert np.allclose(np.array(ours) * sign, reference, atol=1e-12)
        assert np.allclose(euler_from_quaternion(ours), (roll, pitch, yaw), atol=1e-9)


def test_pitch_forward_flu_goes_out_as_ned_nose_down_and_comes_back_the_same():
    nose_down = math.radians(10.0)
    q = quaternion_ned_from_world(0.0, nose_down, math.radians(90.0))  # facing north
    # What a receiver using pymavlink (or MAVSDK) reads from that quaternion:
    roll_n, pitch_n, yaw_n = PymavlinkQuaternion(list(q)).euler
    assert roll_n == pytest.approx(0.0, abs=1e-12)
    assert pitch_n == pytest.approx(-nose_down)  # NED/FRD: negative pitch is nose down
    assert yaw_n == pytest.approx(0.0, abs=1e-12)  # north
    # The body x axis points north and below the horizon (positive NED down).
    forward_ned = np.array(PymavlinkQuaternion(list(q)).dcm) @ np.array([1.0, 0.0, 0.0])
    assert forward_ned[0] > 0.98 and forward_ned[2] > 0.17
    roll, pitch, yaw = world_euler_from_quaternion_ned(q)
    assert (roll, pitch, yaw) == pytest.approx((0.0, nose_down, math.radians(90.0)))


def test_mavsdk_style_attitude_setpoint_decodes_to_flu_world():
    """MAVSDK builds q from (roll, pitch, yaw) in degrees, NED; we must read FLU/ENU."""
    roll_deg, pitch_deg, yaw_deg = 5.0, -8.0, 30.0  # right wing down, nose down, NNE
    q = PymavlinkQuaternion([math.radians(a) for a in (roll_deg, pitch_deg, yaw_deg)]).q
    roll, pitch, yaw = world_euler_from_quaternion_ned(tuple(q))
    assert math.degrees(roll) == pytest.approx(5.0)
    assert math.degrees(pitch) == pytest.approx(8.0)  # FLU: positive is nose down
    assert math.degrees(yaw) == pytest.approx(60.0)  # 30° east of north = 60° north of east


def test_normalised_quaternion_fixes_rounding_and_refuses_non_rotations():
    q = normalised_quaternion((1.001, 0.0, 0.0, 0.0))
    assert q == pytest.approx((1.0, 0.0, 0.0, 0.0))
    assert normalised_quaternion((0.0, 0.0, 0.0, 0.0)) is None  # MAVSDK's "ignore attitude"
    assert normalised_quaternion((math.nan, 0.0, 0.0, 1.0)) is None
    assert normalised_quaternion((2.0, 0.0, 0.0, 0.0)) is None


def test_geodetic_origin_round_trips_and_matches_a_spherical_reference():
    origin = GeodeticOrigin(47.397742, 8.545594, 488.0)
    assert origin.geodetic_from_world((0.0, 0.0, 0.0)) == (47.397742, 8.545594, 488.0)
    for east, north in [(100.0, 0.0), (0.0, 100.0), (-250.0, 180.0)]:
        lat, lon, alt = origin.geodetic_from_world((east, north, 12.0))
        assert alt == pytest.approx(500.0)
        assert origin.world_from_geodetic(lat, lon, alt) == pytest.approx((east, north, 12.0))
        distance = math.hypot(east, north)
        # The haversine sphere (6371 km) and WGS-84 radii at 47° differ by < 0.5 %.
        from_origin = mavextra.distance_lat_lon(origin.latitude_deg, origin.longitude_deg, lat, lon)
        assert from_origin == pytest.approx(distance, rel=5e-3)
        ref_lat, ref_lon = mavextra.gps_offset(
            origin.latitude_deg, origin.longitude_deg, east, north
        )
        assert mavextra.distance_lat_lon(lat, lon, ref_lat, ref_lon) < 5e-3 * distance


def test_global_position_int_fields_are_ned_in_message_units():
    origin = GeodeticOrigin()
    fields = global_position_fields(
        origin, (0.0, 0.0, 10.0), (1.0, 2.0, 0.5), math.radians(0.0), home_z_m=0.4
    )
    assert (fields.vx_cmps, fields.vy_cmps, fields.vz_cmps) == (200, 100, -50)
    assert fields.alt_mm == 498000
    assert fields.relative_alt_mm == 9600
    assert fields.hdg_cdeg == 9000  # facing east
    assert fields.lat_e7 == round(origin.latitude_deg * 1e7)
    facing_south = global_position_fields(origin, (0, 0, 0), (0, 0, 0), -math.pi / 2, 0.0)
    assert facing_south.hdg_cdeg == 18000
    facing_nnw = global_position_fields(origin, (0, 0, 0), (0, 0, 0), math.radians(100.0), 0.0)
    assert facing_nnw.hdg_cdeg == 35000
