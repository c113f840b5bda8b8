"""The SVD homography (eq. 31–34) lands every pixel where direct ray casting does.

The reference here is built independently of ``camera_geometry``: scipy's
rotation for R_wb and the camera axes written out by hand, the ray
intersected with the plane directly.
"""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from companion.estimation.camera_geometry import (
    Attitude,
    CameraIntrinsics,
    MountedCamera,
    body_rotation,
    camera_rotation,
    pixel_ray,
    world_offset_to_pixel,
)
from companion.estimation.ground_homography import (
    MIN_TARGET_DEPRESSION_DEG,
    ground_homography,
    ground_jacobian,
    map_to_ground,
    outline_centre_on_ground,
    pixel_to_ground,
)
from emulator.quadrotor import body_z_axis


def cast_ray(u, v, height, attitude, camera):
    """World direction of pixel (u, v) and where it meets z = −height (None above the horizon)."""
    intr = camera.intrinsics
    fx = 0.5 * intr.width_px / math.tan(math.radians(0.5 * intr.hfov_deg))
    r_wb = Rotation.from_euler(
        "ZYX", [attitude.yaw_rad, attitude.pitch_rad, attitude.roll_rad]
    ).as_matrix()
    t = math.radians(camera.tilt_deg)
    optical = np.array([math.cos(t), 0.0, -math.sin(t)])  # body x pitched down
    right = np.array([0.0, -1.0, 0.0])  # image right = body −y
    down = np.cross(optical, right)  # image down
    d = r_wb @ (
        optical + right * (u - 0.5 * intr.width_px) / fx + down * (v - 0.5 * intr.height_px) / fx
    )
    d /= np.linalg.norm(d)
    if d[2] > -math.sin(math.radians(MIN_TARGET_DEPRESSION_DEG)):
        return d, None
    return d, d[:2] * (-height / d[2])


def random_case(rng):
    camera = MountedCamera(
        CameraIntrinsics(
            int(rng.choice([320, 640, 1280])), int(rng.choice([240, 480])), rng.uniform(50, 120)
        ),
        rng.uniform(0.0, 90.0),
    )
    attitude = Attitude(
        rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-math.pi, math.pi)
    )
    height = float(np.exp(rng.uniform(math.log(0.2), math.log(50.0))))
    u = rng.uniform(0, camera.intrinsics.width_px)
    v = rng.uniform(0, camera.intrinsics.height_px)
    return u, v, height, attitude, camera


def test_homography_matches_ray_casting_over_random_poses_heights_and_pixels():
    rng = np.random.default_rng(31)
    hits = misses = 0
    worst = 0.0
    for _ in range(3000):
        u, v, height, attitude, camera = random_case(rng)
        _, expected = cast_ray(u, v, height, attitude, camera)
        got = pixel_to_ground(u, v, height, attitude, camera)
        if expected is None:
            assert got is None
            misses += 1
            continue
        assert got is not None
        slant = math.hypot(float(np.linalg.norm(expected)), height)
        worst = max(worst, float(np.linalg.norm(np.subtract(got, expected))) / slant)
        hits += 1
    assert hits > 2000 and misses > 100  # both branches really exercised
    assert worst < 1e-6


@pytest.mark.parametrize(
    ("tilt_deg", "pitch_deg", "roll_deg"),
    [(45.0, -15.0, 0.0), (20.0, 0.0, 0.0), (10.0, -10.0, 25.0), (60.0, -40.0, -30.0)],
)
def test_corners_above_the_horizon_do_not_spoil_pixels_below_it(tilt_deg, pitch_deg, roll_deg):
    camera = MountedCamera(CameraIntrinsics(640, 480, 90.0), tilt_deg)
    attitude = Attitude(math.radians(roll_deg), math.radians(pitch_deg), 0.7)
    corners = [(0, 0), (640, 0), (0, 480), (640, 480)]
    assert any(cast_ray(u, v, 10.0, attitude, camera)[1] is None for u, v in corners)
    checked = 0
    for u in np.linspace(0, 640, 17):
        for v in np.linspace(0, 480, 13):
            _, expected = cast_ray(u, v, 10.0, attitude, camera)
            got = pixel_to_ground(u, v, 10.0, attitude, camera)
            if expected is None:
                assert got is None
                continue
            checked += 1
            slant = math.hypot(float(np.linalg.norm(expected)), 10.0)
            assert np.linalg.norm(np.subtract(got, expected)) < 1e-6 * slant
    assert checked > 20


def test_pixel_above_the_horizon_or_no_plane_below_gives_none():
    camera = MountedCamera()
    nose_up = Attitude(0.0, math.radians(-30.0), 0.0)  # top rows look 21° above the horizon
    assert cast_ray(320, 0, 10.0, nose_up, camera)[0][2] > 0.0
    assert pixel_to_ground(320, 0, 10.0, nose_up, camera) is None
    assert pixel_to_ground(320, 480, 10.0, nose_up, camera) is not None
    assert pixel_to_ground(320, 240, 0.0, Attitude(0, 0, 0), camera) is None
    assert pixel_to_ground(320, 240, -1.0, Attitude(0, 0, 0), camera) is None


def test_level_camera_sees_what_the_conventions_say():
    camera = MountedCamera(CameraIntrinsics(640, 480, 90.0), 45.0)
    level = Attitude(0.0, 0.0, 0.0)
    # 45° down from 10 m: the centre of the image is 10 m ahead.
    assert pixel_to_ground(320, 240, 10.0, level, camera) == pytest.approx((10.0, 0.0), abs=1e-9)
    right = pixel_to_ground(480, 240, 10.0, level, camera)
    assert right is not None and right[1] < 0.0  # image right is the UAV's right (−y)
    lower = pixel_to_ground(320, 400, 10.0, level, camera)
    assert lower is not None and 0.0 < lower[0] < 10.0  # lower in the image is closer
    facing_y = pixel_to_ground(320, 240, 10.0, Attitude(0.0, 0.0, math.pi / 2), camera)
    assert facing_y == pytest.approx((0.0, 10.0), abs=1e-9)
    nose_down = pixel_to_ground(320, 240, 10.0, Attitude(0.0, math.radians(15.0), 0.0), camera)
    assert nose_down == pytest.approx((10.0 / math.tan(math.radians(60.0)), 0.0), abs=1e-9)
    left_up = pixel_to_ground(320, 240, 10.0, Attitude(math.radians(10.0), 0.0, 0.0), camera)
    assert left_up is not None and left_up[1] > 0.0  # belly turns left, so does the view
    straight_down = MountedCamera(CameraIntrinsics(), 90.0)
    assert pixel_to_ground(320, 240, 7.0, level, straight_down) == pytest.approx((0, 0), abs=1e-9)


def test_attitude_convention_is_the_emulators():
    rng = np.random.default_rng(5)
    for _ in range(50):
        roll, pitch, yaw = rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3)
        np.testing.assert_allclose(
            body_rotation(roll, pitch, yaw)[:, 2], body_z_axis(roll, pitch, yaw), atol=1e-12
        )
        # A camera tilted 90° looks along −body z.
        optical = camera_rotation(roll, pitch, yaw, 90.0) @ np.array([0.0, 0.0, 1.0])
        np.testing.assert_allclose(optical, -body_z_axis(roll, pitch, yaw), atol=1e-12)


def test_projecting_a_ground_point_and_casting_it_back_is_the_identity():
    rng = np.random.default_rng(7)
    camera = MountedCamera()
    intr = camera.intrinsics
    done = 0
    while done < 200:
        attitude = Attitude(rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), rng.uniform(-3, 3))
        height = rng.uniform(0.5, 20.0)
        point = np.array([rng.uniform(-30, 30), rng.uniform(-30, 30), -height])
        pixel = world_offset_to_pixel(point, attitude, camera)
        if pixel is None or not (
            0 <= pixel[0] <= intr.width_px and 0 <= pixel[1] <= intr.height_px
        ):
            continue
        ray = camera_rotation(*attitude, camera.tilt_deg) @ pixel_ray(*pixel, intr)
        np.testing.assert_allclose(ray, point / np.linalg.norm(point), atol=1e-12)
        got = pixel_to_ground(pixel[0], pixel[1], height, attitude, camera)
        if got is None:  # within a degree of the horizon
            continue
        np.testing.assert_allclose(got, point[:2], rtol=0, atol=1e-7 * np.linalg.norm(point))
        done += 1


def test_jacobian_is_the_derivative_of_the_ground_map():
    rng = np.random.default_rng(11)
    camera = MountedCamera()
    for _ in range(100):
        attitude = Attitude(rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-3, 3))
        u, v = rng.uniform(20, 620), rng.uniform(20, 460)
        g = ground_homography(10.0, attitude, camera, (u, v))
        if g is None:
            continue
        step = 1e-3
        numeric = np.column_stack(
            [
                np.subtract(map_to_ground(g, u + step, v), map_to_ground(g, u - step, v)),
                np.subtract(map_to_ground(g, u, v + step), map_to_ground(g, u, v - step)),
            ]
        ) / (2 * step)
        np.testing.assert_allclose(ground_jacobian(g, u, v), numeric, rtol=1e-5, atol=1e-9)


def _image_polygon_centroid(points: np.ndarray) -> tuple[float, float]:
    x, y = points[:, 0], points[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    return (x + xn) @ cross / (6.0 * area), (y + yn) @ cross / (6.0 * area)


def test_a_discs_outline_mapped_to_the_ground_finds_its_centre_where_its_image_centroid_does_not():
    # The last metre of a descent: a 0.5 m disc 0.3-0.6 m ahead of a UAV 0.6-1.2 m up,
    # seen by the 45° camera. The image centroid is pulled toward the UAV (the near
    # half looks larger); the outline's centroid on the ground is the disc's centre.
    camera = MountedCamera(CameraIntrinsics(640, 480, 90.0), 45.0)
    rng = np.random.default_rng(3)
    biases = []
    for _ in range(50):
        height = rng.uniform(0.6, 1.2)
        attitude = Attitude(rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-3, 3))
        ahead = rng.uniform(0.3, 0.6)
        yaw = attitude.yaw_rad
        centre = np.array([ahead * math.cos(yaw), ahead * math.sin(yaw)])
        angles = np.linspace(0.0, 2.0 * math.pi, 72, endpoint=False)
        rim = centre + 0.25 * np.column_stack([np.cos(angles), np.sin(angles)])
        pixels = np.array(
            [world_offset_to_pixel(np.array([x, y, -height]), attitude, camera) for x, y in rim]
        )
        g = ground_homography(height, attitude, camera, _image_polygon_centroid(pixels))
        assert g is not None
        found = outline_centre_on_ground(g, pixels)
        assert found is not None
        assert math.dist(found, centre) < 0.002
        naive = map_to_ground(g, *_image_polygon_centroid(pixels))
        toward_uav = -float(np.dot(np.subtract(naive, centre), centre / ahead))
        biases.append(toward_uav)
    assert min(biases) > 0.0 and max(biases) > 0.03  # what the outline removes


def test_an_outline_across_the_horizon_or_degenerate_gives_none():
    camera = MountedCamera(CameraIntrinsics(640, 480, 90.0), 0.0)  # looking at the horizon
    attitude = Attitude(0.0, 0.0, 0.0)
    g = ground_homography(2.0, attitude, camera, (320.0, 400.0))
    assert g is not None
    across = np.array([[300.0, 100.0], [340.0, 100.0], [340.0, 400.0], [300.0, 400.0]])
    assert outline_centre_on_ground(g, across) is None  # its top is above the horizon
    assert outline_centre_on_ground(g, np.array([[320.0, 400.0], [330.0, 410.0]])) is None
    line = np.array([[320.0, 400.0], [330.0, 410.0], [340.0, 420.0]])
    assert outline_centre_on_ground(g, line) is None
