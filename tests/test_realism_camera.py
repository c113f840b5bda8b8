"""The field profile's camera holds to its SPEC §5.6 magnitudes, and the companion copes with it.

Measured on rendered frames and on the companion's own objects: capture
latency and its jitter, where the lens puts a point (and that the companion's
undistortion with the true coefficients takes it back), the smear of motion
blur, the red clutter placed and seen, the sun's shadow and glare, the
calibration's error, and that the estimator picks the pad among red clutter
and measures the barometer's bias from the pad's size.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from companion.estimation.camera_geometry import CameraIntrinsics, MountedCamera
from companion.estimation.height_bias import HeightBiasFilter
from companion.estimation.vision_estimator import VisionEstimator, VisionEstimatorConfig
from companion.messages import CameraFrame, RoverState, VehicleTelemetry
from companion.sensing.red_target_detector import RedTargetDetector
from emulator.camera_effects import FieldCamera, glare_xy, motion_blur_kernel
from emulator.camera_model import PinholeCamera
from emulator.camera_renderer import CameraRenderer
from emulator.camera_scenery import TexturedPlane, photo_ground_texture
from emulator.realism import FIELD, IDEAL
from emulator.realism.camera_delivery import FrameDelivery
from emulator.realism.camera_field import companion_calibration, field_camera, true_lens
from emulator.realism.clutter import MIN_CLEARANCE_M, place_clutter
from emulator.rover_motion import RoverMotion
from emulator.scenario import CameraSpec, DisturbanceSpec, RoverSpec, StraightPath

CAMERA = CameraSpec()
ROVER = RoverSpec(path=StraightPath(), speed_mps=2.0)
MODEL = PinholeCamera.from_spec(CAMERA)
UAV = np.array([0.0, 0.0, 6.0])
R_LEVEL = MODEL.camera_to_world_rotation(0.0, 0.0, 0.0)


def _rover_at(x: float, y: float = 0.0, heading: float = 0.0) -> RoverState:
    return RoverState(0.0, (x, y, 0.4), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), heading, 0.0)


def _renderer(field: FieldCamera | None, seed: int = 0) -> CameraRenderer:
    return CameraRenderer(
        CAMERA, DisturbanceSpec(), ROVER, np.random.default_rng(seed), field=field
    )


def _red_mask(image: np.ndarray) -> np.ndarray:
    b, g, r = (image[..., i].astype(int) for i in range(3))
    return ((r > 60) & (r > 2 * np.maximum(g, b))).astype(np.uint8)


def _centroid(mask: np.ndarray) -> np.ndarray:
    m = cv2.moments(mask, binaryImage=True)
    return np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])


def test_frames_arrive_60_ms_late_with_10_ms_jitter_in_order_stamped_on_arrival():
    delivery = FrameDelivery(FIELD, seed=3)
    image = np.zeros((2, 2, 3), np.uint8)
    arrived = []
    for k in range(3000):
        delivery.push(CameraFrame(k / 30.0, image, seq=k))
        frame = delivery.take(k / 30.0 + 0.5 / 30.0)  # a reader polling between frames
        while frame is not None:
            arrived.append(frame)
            frame = delivery.take(k / 30.0)
    latencies = np.array(delivery.latencies_s)
    assert latencies.mean() == pytest.approx(0.060, abs=0.002)
    assert latencies.std() == pytest.approx(0.010, rel=0.2)
    stamps = [f.t_s for f in arrived]
    assert stamps == sorted(stamps)
    assert all(
        f.t_s - f.seq / 30.0 == pytest.approx(lat)
        for f, lat in zip(arrived, latencies, strict=True)
    )
    assert FrameDelivery(IDEAL, seed=3).active is False


def test_the_lens_puts_the_pad_where_brown_conrady_says_and_undistorting_takes_it_back():
    lens_only = FieldCamera(lens=true_lens(FIELD, CAMERA))
    # The pad far off-axis, where k1 = -0.2 moves it by tens of pixels.
    ray = MODEL.pixel_ray_world(80.0, 400.0, MODEL.camera_to_world_rotation(0.0, 0.0, 0.0))
    p = UAV + (0.4 - UAV[2]) / ray[2] * ray
    rover = _rover_at(p[0], p[1])
    pinhole = _centroid(_red_mask(_renderer(None).render(0.0, UAV, 0, 0, 0, rover).image_bgr))
    seen = _centroid(_red_mask(_renderer(lens_only).render(0.0, UAV, 0, 0, 0, rover).image_bgr))
    expected = true_lens(FIELD, CAMERA).distort(pinhole[None, :])[0]
    assert np.linalg.norm(seen - pinhole) > 20.0
    assert np.linalg.norm(seen - expected) < 1.0
    calibrated = CameraIntrinsics(
        focal_px=MODEL.focal_px,
        principal_px=(MODEL.cx_px, MODEL.cy_px),
        k1=FIELD.lens_k1,
        k2=FIELD.lens_k2,
    )
    assert np.linalg.norm(np.subtract(calibrated.undistort(*seen), pinhole)) < 1.0


def test_the_companion_calibration_is_off_by_the_spec_errors():
    for index in range(5):
        cal = companion_calibration(FIELD, CAMERA, seed=1, index=index)
        assert abs(cal.focal_px / MODEL.focal_px - 1.0) == pytest.approx(0.02)
        offset = math.dist(cal.principal_px, (MODEL.cx_px, MODEL.cy_px))
        assert offset == pytest.approx(4.0)
        assert (cal.k1, cal.k2) == (FIELD.lens_k1, FIELD.lens_k2)


def test_motion_during_the_exposure_smears_the_pad_along_its_image_motion():
    def renderer(field):
        rng = np.random.default_rng(0)
        return CameraRenderer(
            CAMERA, DisturbanceSpec(), ROVER, rng, field=field, sensor_noise_std=0
        )

    blurred = renderer(FieldCamera(exposure_time_s=FIELD.exposure_time_s))
    still = renderer(None)
    for r in (blurred, still):
        r.render(0.0, UAV, 0, 0, 0, _rover_at(6.0))
    # The pad slides 0.3 m across the line of sight in 1/30 s: its pixel velocity × 8 ms.
    moved = _rover_at(6.0, 0.3)
    a = blurred.render(1.0 / 30.0, UAV, 0, 0, 0, moved).image_bgr.astype(float)
    b = still.render(1.0 / 30.0, UAV, 0, 0, 0, moved).image_bgr
    before = MODEL.project_world_points(np.array([[6.0, 0.0, 0.4]]), UAV, R_LEVEL)[0]
    after = MODEL.project_world_points(np.array([[6.0, 0.3, 0.4]]), UAV, R_LEVEL)[0]
    smear = (after[0] - before[0]) * 30.0 * FIELD.exposure_time_s
    assert 2.0 < abs(smear[0]) < 4.0 and abs(smear[1]) < 0.5
    expected = cv2.filter2D(b, -1, motion_blur_kernel(smear)).astype(float)
    ys, xs = np.nonzero(_red_mask(b))
    disc = (slice(ys.min() - 4, ys.max() + 5), slice(xs.min() - 6, xs.max() + 7))
    assert np.abs(a[disc] - expected[disc]).mean() < 0.25 * np.abs(a[disc] - b[disc]).mean()
    assert motion_blur_kernel(np.array([0.5, 0.0])) is None
    assert motion_blur_kernel(np.array([6.0, 0.0])).sum() == pytest.approx(1.0)


def test_the_sun_glare_sits_toward_the_sun_height_over_tan_elevation_ahead():
    sun = FieldCamera(sun_elevation_deg=45.0, sun_azimuth_rad=0.0).sun_direction
    spot = glare_xy(np.array([0.0, 0.0, 2.4]), 0.4, sun, lobe_deg=6.0)
    assert spot.mean(axis=0) == pytest.approx([2.0, 0.0], abs=1e-9)
    # A glossy pad under the glare loses red: fewer red pixels than without the sun.
    field = FieldCamera(glare_lobe_deg=6.0, sun_elevation_deg=45.0, sun_azimuth_rad=0.0)
    uav = np.array([-2.0, 0.0, 2.4])
    with_sun = _red_mask(_renderer(field).render(0.0, uav, 0, 0, 0, _rover_at(0.0)).image_bgr)
    without = _red_mask(_renderer(None).render(0.0, uav, 0, 0, 0, _rover_at(0.0)).image_bgr)
    assert with_sun.sum() < 0.9 * without.sum()


def test_the_uav_shadow_darkens_the_pad_when_the_sun_is_behind():
    field = FieldCamera(shadow_depth=0.5, sun_elevation_deg=45.0, sun_azimuth_rad=math.pi)
    uav = np.array([-1.2, 0.0, 1.6])  # shadow falls 1.2 m ahead: on the pad
    shaded = _renderer(field).render(0.0, uav, 0, 0, 0, _rover_at(0.0)).image_bgr
    plain = _renderer(None).render(0.0, uav, 0, 0, 0, _rover_at(0.0)).image_bgr
    darker = shaded.astype(int).sum(axis=2) < 0.7 * plain.astype(int).sum(axis=2)
    assert darker.sum() > 500


def test_red_clutter_stands_beside_the_path_and_is_seen_from_the_approach():
    motion = RoverMotion(ROVER)
    objects = place_clutter(FIELD, motion, seed=4, max_time_s=120.0)
    assert [o.name for o in objects] == ["car", "sign", "roof"]
    track = np.array([motion.state_at(t).position_m[:2] for t in np.linspace(0, 40, 400)])
    for obj in objects:
        distance = np.hypot(*(track - np.asarray(obj.centre_m[:2])).T).min()
        assert MIN_CLEARANCE_M <= distance <= FIELD.clutter_range_m + 4.0
    # Seen: over the first 20 s of a chase 8 m behind and 10 m up, every object is in view.
    field = field_camera(FIELD, CAMERA, motion, seed=4, index=0, max_time_s=120.0)
    renderer = _renderer(field)
    seen = set()
    for t in np.arange(0.0, 20.0, 0.5):
        rover = motion.state_at(t)
        uav = np.array([rover.position_m[0] - 8.0, 0.0, 10.0])
        r_wc = MODEL.camera_to_world_rotation(0.0, 0.0, 0.0)
        for obj in objects:
            pixels, front = MODEL.project_world_points(obj.outline_m(), uav, r_wc)
            inside = front & (pixels[:, 0] >= 0) & (pixels[:, 0] < 640)
            inside &= (pixels[:, 1] >= 0) & (pixels[:, 1] < 480)
            if inside.any():
                seen.add(obj.name)
        renderer.render(t, uav, 0, 0, 0, rover)
    assert len(seen) >= 2


def test_the_photo_ground_is_real_texture_with_no_red():
    ground = photo_ground_texture()
    cr = cv2.cvtColor(ground, cv2.COLOR_BGR2YCrCb)[..., 1]
    assert cr.max() < 155  # the detector's red threshold
    assert ground.std() > 15.0  # texture, not a flat colour


def test_the_estimator_picks_the_pad_among_red_clutter_the_paper_detector_gives_up_on():
    roof = TexturedPlane("roof", (14.0, 2.0, 3.0), (1, 0, 0), (0, 1, 0), (6.0, 4.0), "terracotta")
    field = FieldCamera(clutter=(roof,))
    uav = np.array([0.0, 0.0, 8.0])
    frame = _renderer(field).render(0.0, uav, 0, 0, 0, _rover_at(8.0))
    detector = RedTargetDetector()
    assert not detector.detect(frame).found  # the largest red blob is the roof
    camera = MountedCamera(CameraIntrinsics(), 45.0)
    estimator = VisionEstimator(VisionEstimatorConfig(camera=camera), detector)
    telemetry = VehicleTelemetry(0.0, tuple(uav), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
    estimate = estimator.update(telemetry, frame, None)
    assert estimate is not None
    assert estimate.rel_position_m[0] == pytest.approx(8.0, abs=0.15)
    assert estimate.rel_position_m[1] == pytest.approx(0.0, abs=0.15)


def test_the_pad_size_measures_a_barometer_bias():
    filt = HeightBiasFilter()
    rng = np.random.default_rng(0)
    true_bias = 0.5
    for k in range(150):
        true_h = 6.0 - 0.03 * k
        reported = true_h + true_bias
        corrected = reported - filt.bias_m
        radius_px = 57.0 / true_h  # f·(D/2)/range, range ≈ 1.4·h down the 45° camera
        ratio = (corrected / true_h) ** 2 * (1.0 + rng.normal(0.0, 1.0 / radius_px))
        filt.update(k / 30.0, reported, ratio, math.pi * radius_px**2)
    assert filt.bias_m == pytest.approx(true_bias, abs=0.08)


def test_a_field_camera_renders_the_same_frames_for_the_same_seed():
    motion = RoverMotion(ROVER)

    def frames(seed):
        field = field_camera(FIELD, CAMERA, motion, seed=seed, index=0, max_time_s=60.0)
        renderer = _renderer(field, seed)
        out = []
        for t in (0.0, 1.0 / 30.0, 2.0 / 30.0):
            rover = motion.state_at(t)
            uav = np.array([rover.position_m[0] - 8.0, 0.3, 10.0])
            out.append(renderer.render(t, uav, 0.02, 0.05, 0.0, rover).image_bgr)
        return out

    assert all(np.array_equal(a, b) for a, b in zip(frames(2), frames(2), strict=True))
    assert not all(np.array_equal(a, b) for a, b in zip(frames(2), frames(3), strict=True))


def test_the_field_camera_draws_nothing_the_ideal_one_does_not_when_it_adds_nothing():
    rover = _rover_at(8.0)
    plain = _renderer(None).render(0.0, UAV, 0, 0, 0, rover).image_bgr
    empty = _renderer(FieldCamera()).render(0.0, UAV, 0, 0, 0, rover).image_bgr
    assert np.array_equal(plain, empty)
