"""The red-target detector finds the pad's disc in rendered frames, or says it is not there.

Every frame is drawn by the emulator's renderer (ground texture, exposure
drift, sensor noise); the truth is the pinhole model's projection of the
pad centre. Rule under test for occlusion: a small occlusion still yields a
detection, pulled towards the visible part; a heavy one (half the disc or
more, or a disc cut in two) yields none, because the blob is no longer an
ellipse (``Verdict.NOT_ELLIPTICAL``) or is split in two rivals
(``Verdict.AMBIGUOUS``).
"""

import math

import cv2
import numpy as np
import pytest

from companion.messages import CameraFrame, RoverState
from companion.sensing.red_target_detector import DetectorConfig, RedTargetDetector, Verdict
from emulator.camera_model import PinholeCamera
from emulator.camera_renderer import (
    TARGET_DIAMETER_M,
    CameraRenderer,
    GroundDisc,
    WorldPolygon,
)
from emulator.scenario import CameraSpec, DisturbanceSpec, RoverSpec, StraightPath

CAMERA = CameraSpec()
ROVER = RoverSpec(path=StraightPath())
MODEL = PinholeCamera.from_spec(CAMERA)
HOVER = np.array([0.0, 0.0, 10.0])  # the paper's tracking height
LOW = np.array([0.0, 0.0, 4.0])  # late in a descent: a bigger disc
LEVEL = (0.0, 0.0, 0.0)
R_LEVEL = MODEL.camera_to_world_rotation(*LEVEL)


def _renderer(seed=0, disturbance=None, **kwargs):
    disturbance = disturbance or DisturbanceSpec()
    return CameraRenderer(CAMERA, disturbance, ROVER, np.random.default_rng(seed), **kwargs)


def _rover_at_pixel(u, v, uav=HOVER, attitude=LEVEL, heading=0.0):
    """The rover placed so its pad centre is seen at pixel (u, v)."""
    ray = MODEL.pixel_ray_world(u, v, MODEL.camera_to_world_rotation(*attitude))
    p = uav + (ROVER.pad_height_m - uav[2]) / ray[2] * ray
    return RoverState(0.0, tuple(p), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), heading, 0.0)


def _project(points, uav, attitude=LEVEL):
    R_wc = MODEL.camera_to_world_rotation(*attitude)
    pixels, in_front = MODEL.project_world_points(np.asarray(points, float), uav, R_wc)
    assert in_front.all()
    return pixels


def _disc_outline(rover, uav, attitude=LEVEL):
    angles = np.linspace(0, 2 * math.pi, 64, endpoint=False)
    x, y, z = rover.position_m
    r = TARGET_DIAMETER_M / 2
    points = np.stack([x + r * np.cos(angles), y + r * np.sin(angles), np.full(64, z)], 1)
    return _project(points, uav, attitude)


def _detect(rover, uav=HOVER, attitude=LEVEL, seed=0, detector=None, **renderer_kwargs):
    frame = _renderer(seed, **renderer_kwargs).render(0.0, uav, *attitude, rover)
    return (detector or RedTargetDetector()).detect_with_verdict(frame)


def test_target_in_view_is_found_within_a_pixel_of_its_projected_centre():
    rng = np.random.default_rng(10)
    detector = RedTargetDetector()
    checked = 0
    for i in range(40):
        attitude = tuple(rng.uniform(-0.3, 0.3, 3))
        uav = np.array([0.0, 0.0, rng.uniform(4.0, 12.0)])
        rover = _rover_at_pixel(
            rng.uniform(60, 580), rng.uniform(60, 420), uav, attitude, rng.uniform(-3, 3)
        )
        outline = _disc_outline(rover, uav, attitude)
        if cv2.contourArea(outline.astype(np.float32)) < 2.0 * detector.config.min_area_px:
            continue  # grazing views near the horizon: too small by design, tested below
        detection, verdict = _detect(rover, uav, attitude, seed=i, detector=detector)
        assert verdict is Verdict.FOUND
        true = _project([rover.position_m], uav, attitude)[0]
        assert np.hypot(*(np.array(detection.pixel_xy) - true)) < 1.0
        checked += 1
    assert checked >= 25


def test_the_outline_handed_over_is_the_projected_discs_own_within_a_pixel():
    # Low and oblique, as in the last metres: the estimator maps this outline to the
    # ground, where its centroid is the disc's centre (test_ground_homography).
    rng = np.random.default_rng(11)
    for i in range(10):
        uav = np.array([0.0, 0.0, rng.uniform(1.2, 3.0)])
        attitude = tuple(rng.uniform(-0.2, 0.2, 3))
        rover = _rover_at_pixel(rng.uniform(150, 490), rng.uniform(150, 330), uav, attitude)
        detection, verdict = _detect(rover, uav, attitude, seed=i)
        assert verdict is Verdict.FOUND
        outline = np.array(detection.outline_px, dtype=np.float32).reshape(-1, 2)
        assert len(outline) >= 8
        truth = _disc_outline(rover, uav, attitude).astype(np.float32)
        # every vertex within a pixel and a half of the true rim (pixels and morphology),
        # the areas alike (the mask takes in the rim's anti-aliased half pixel), and the
        # centroids within a fifth of a pixel
        for u, v in outline:
            assert abs(cv2.pointPolygonTest(truth, (float(u), float(v)), True)) < 1.5
        assert cv2.contourArea(outline) == pytest.approx(cv2.contourArea(truth), rel=0.06)
        m, t = cv2.moments(outline), cv2.moments(truth)
        assert (
            math.dist(
                (m["m10"] / m["m00"], m["m01"] / m["m00"]),
                (t["m10"] / t["m00"], t["m01"] / t["m00"]),
            )
            < 0.2
        )


def test_centred_target_at_hover_height():
    rover = _rover_at_pixel(MODEL.cx_px, MODEL.cy_px)
    detection, verdict = _detect(rover)
    assert verdict is Verdict.FOUND and detection.found
    assert detection.pixel_xy == pytest.approx((MODEL.cx_px, MODEL.cy_px), abs=0.5)
    # The 0.5 m disc from 14 m: an ellipse of ≈ 5.7 × 4 px semi-axes.
    assert 50 < detection.area_px < 110


def _rover_with_disc_edge_at(u_edge, v, uav=HOVER):
    """A rover whose disc's leftmost image point is at column ``u_edge``."""
    u = 40.0
    for _ in range(4):  # perspective is nearly affine this locally: converges in a few steps
        rover = _rover_at_pixel(u, v, uav)
        u += u_edge - _disc_outline(rover, uav)[:, 0].min()
    return rover


def test_target_near_the_border_but_whole_is_found():
    rover = _rover_with_disc_edge_at(4.0, 240.0)
    detection, verdict = _detect(rover)
    assert verdict is Verdict.FOUND
    true = _project([rover.position_m], HOVER)[0]
    assert np.hypot(*(np.array(detection.pixel_xy) - true)) < 1.0


def test_target_clipped_by_the_border_is_not_reported():
    for edge in (-1.0, -3.0, -6.0):
        detection, verdict = _detect(_rover_with_disc_edge_at(edge, 240.0))
        assert not detection.found and detection.pixel_xy is None
        assert verdict is Verdict.AT_BORDER


def test_absent_target_gives_no_detection_over_many_frames():
    renderer = _renderer(seed=11)
    detector = RedTargetDetector()
    rng = np.random.default_rng(11)
    for i in range(300):
        uav = np.array([*rng.uniform(-200, 200, 2), rng.uniform(2.0, 20.0)])
        attitude = tuple(rng.uniform(-0.4, 0.4, 3))
        behind = uav[:2] - 60.0 * np.array([math.cos(attitude[2]), math.sin(attitude[2])])
        rover = RoverState(0.0, (*behind, 0.4), (0, 0, 0), (0, 0, 0), 0.0, 0.0)
        detection, verdict = detector.detect_with_verdict(
            renderer.render(i / 30, uav, *attitude, rover)
        )
        assert not detection.found
        assert verdict is Verdict.NO_RED


def test_target_too_far_away_is_too_small():
    far = np.array([0.0, 0.0, 24.0])
    rover = _rover_at_pixel(320.0, 120.0, far)  # ≈ 50 m away: a disc of a dozen pixels
    detection, verdict = _detect(rover, far)
    assert not detection.found
    assert verdict is Verdict.TOO_SMALL


def _occluder_over_disc(rover, x_from_m, x_to_m, y_from_m=-0.4, y_to_m=0.4):
    """A dark plate 5 cm above the pad covering a band of the disc (rover frame, heading 0)."""
    x, y, z = rover.position_m
    zz = z + 0.05
    return WorldPolygon(
        (
            (x + x_from_m, y + y_from_m, zz),
            (x + x_to_m, y + y_from_m, zz),
            (x + x_to_m, y + y_to_m, zz),
            (x + x_from_m, y + y_to_m, zz),
        ),
        (60, 60, 60),
    )


def test_small_occlusion_is_detected_pulled_towards_the_visible_part():
    rover = _rover_at_pixel(320.0, 240.0, LOW)
    true = _project([rover.position_m], LOW)[0]
    occluder = _occluder_over_disc(rover, 0.19, 0.6)  # hides the far 12 % of the diameter
    detection, verdict = _detect(rover, LOW, occluders=[occluder])
    assert verdict is Verdict.FOUND
    x, y, z = rover.position_m
    towards_occluder = _project([(x + 0.25, y, z)], LOW)[0] - true
    shift = np.array(detection.pixel_xy) - true
    radius_px = np.linalg.norm(towards_occluder)
    assert shift @ towards_occluder < 0.0  # moved away from the hidden part ...
    assert np.linalg.norm(shift) < 0.25 * radius_px  # ... and by a fraction of the radius


@pytest.mark.parametrize(
    ("uav", "x_from", "x_to"),
    [
        (LOW, 0.0, 0.6),  # the far half hidden
        (LOW, -0.6, 0.05),  # all but a far cap hidden
        # From the tracking height a half disc (≈ 40 px) cannot be told from a smaller
        # ellipse; its centroid error (0.42 r ≈ 0.1 m) is what the filter absorbs.
        # Two thirds hidden leaves a blob below ``min_area_px``.
        (HOVER, -0.15, 0.6),
    ],
)
def test_heavy_occlusion_is_rejected(uav, x_from, x_to):
    rover = _rover_at_pixel(320.0, 240.0, uav)
    detection, verdict = _detect(rover, uav, occluders=[_occluder_over_disc(rover, x_from, x_to)])
    assert not detection.found
    assert verdict in (Verdict.NOT_ELLIPTICAL, Verdict.TOO_SMALL)


def test_disc_cut_in_two_is_rejected():
    rover = _rover_at_pixel(320.0, 240.0, LOW)
    bar = _occluder_over_disc(rover, -0.05, 0.05)  # a 10 cm bar across the middle
    detection, verdict = _detect(rover, LOW, occluders=[bar])
    assert not detection.found
    assert verdict in (Verdict.NOT_ELLIPTICAL, Verdict.AMBIGUOUS)


def test_smaller_red_distractor_beside_the_pad_does_not_win():
    for uav in (HOVER, LOW):
        rover = _rover_at_pixel(320.0, 240.0, uav)
        x, y, _ = rover.position_m
        # 0.3 m disc on the ground 1.5 m to the side, nearer the camera than the pad.
        distractor = GroundDisc((x - 1.0, y + 1.5, 0.0), 0.15)
        detection, verdict = _detect(rover, uav, distractors=[distractor])
        assert verdict is Verdict.FOUND
        true = _project([rover.position_m], uav)[0]
        assert np.hypot(*(np.array(detection.pixel_xy) - true)) < 1.0


def test_small_distractor_alone_is_below_the_minimum_area():
    rover = _rover_at_pixel(320.0, 240.0, HOVER)
    x, y, _ = rover.position_m
    hidden_pad = _occluder_over_disc(rover, -0.6, 0.6, -0.6, 0.6)
    distractor = GroundDisc((x - 1.0, y + 1.5, 0.0), 0.1)  # a 0.2 m disc
    detection, verdict = _detect(rover, occluders=[hidden_pad], distractors=[distractor])
    assert not detection.found
    assert verdict is Verdict.TOO_SMALL


def test_distractor_as_big_as_the_target_makes_the_frame_ambiguous():
    rover = _rover_at_pixel(320.0, 240.0, LOW)
    x, y, _ = rover.position_m
    twin = GroundDisc((x, y + 1.2, 0.0), TARGET_DIAMETER_M / 2 * 1.05)
    detection, verdict = _detect(rover, LOW, distractors=[twin])
    assert not detection.found
    assert verdict is Verdict.AMBIGUOUS


@pytest.mark.parametrize("exposure", [0.5, 1.5])
def test_found_under_dim_and_bright_exposure(exposure):
    rover = _rover_at_pixel(300.0, 260.0)
    frame = _renderer(gain_std=0.0).render(0.0, HOVER, *LEVEL, rover)
    image = cv2.convertScaleAbs(frame.image_bgr, alpha=exposure)
    detection = RedTargetDetector().detect(CameraFrame(0.0, image))
    assert detection.found
    true = _project([rover.position_m], HOVER)[0]
    assert np.hypot(*(np.array(detection.pixel_xy) - true)) < 1.0


def test_detected_jitter_has_the_scenario_pixel_noise_std():
    rover = _rover_at_pixel(320.0, 240.0, HOVER)
    true = _project([rover.position_m], HOVER)[0]
    detector = RedTargetDetector()
    for noise_px in (0.0, 1.0):
        renderer = _renderer(seed=12, disturbance=DisturbanceSpec(pixel_noise_px=noise_px))
        detections = [
            detector.detect(renderer.render(i / 30, HOVER, *LEVEL, rover)) for i in range(400)
        ]
        assert all(d.found for d in detections)
        errors = np.array([d.pixel_xy for d in detections]) - true
        if noise_px == 0.0:
            assert errors.std(axis=0).max() < 0.2
        else:
            assert errors.std(axis=0) == pytest.approx([noise_px, noise_px], rel=0.15)
        assert np.abs(errors.mean(axis=0)).max() < 0.3


def test_detection_carries_the_frame_time_and_follows_the_frame_size():
    small = CameraSpec(width_px=320, height_px=240)
    model = PinholeCamera.from_spec(small)
    ray = model.pixel_ray_world(100.0, 150.0, model.camera_to_world_rotation(*LEVEL))
    p = LOW + (0.4 - LOW[2]) / ray[2] * ray
    rover = RoverState(0.0, tuple(p), (0, 0, 0), (0, 0, 0), 0.0, 0.0)
    renderer = CameraRenderer(small, DisturbanceSpec(), ROVER, np.random.default_rng(0))
    detector = RedTargetDetector()
    detector.detect(_renderer().render(0.0, HOVER, *LEVEL, _rover_at_pixel(320, 240)))
    detection = detector.detect(renderer.render(12.5, LOW, *LEVEL, rover))
    assert detection.t_s == 12.5 and detection.found
    assert detection.pixel_xy == pytest.approx((100.0, 150.0), abs=1.0)


def test_minimum_area_is_configurable():
    rover = _rover_at_pixel(MODEL.cx_px, MODEL.cy_px)
    strict = RedTargetDetector(DetectorConfig(min_area_px=500.0))
    detection, verdict = _detect(rover, detector=strict)
    assert not detection.found and verdict is Verdict.TOO_SMALL


class _WholeFrameDetector(RedTargetDetector):
    """The paper's detector on the whole frame: the reference the region search must equal."""

    def _red_regions(self, image):
        return [(0, 0, image.shape[1], image.shape[0])]


def test_searching_only_the_red_region_gives_the_whole_frame_result():
    """300 frames of targets near and far, tilted, with distractors and lost pads: the fast
    detector (region found on every third row) reports exactly what the whole-frame one does.
    One detector of each runs through all of them, so stale buffers would show."""
    rng = np.random.default_rng(7)
    fast, whole = RedTargetDetector(), _WholeFrameDetector()
    verdicts = set()
    for i in range(300):
        height = rng.uniform(1.5, 25.0)
        attitude = tuple(rng.uniform(-0.25, 0.25, 3))
        u, v = rng.uniform(-40, 680), rng.uniform(-40, 520)  # some off the frame
        rover = _rover_at_pixel(u, v, np.array([0.0, 0.0, height]), attitude, rng.uniform(-3, 3))
        distractors = [
            GroundDisc(
                (
                    rover.position_m[0] + rng.uniform(-4, 4),
                    rover.position_m[1] + rng.uniform(-4, 4),
                    0.0,
                ),
                rng.uniform(0.05, 0.3),
            )
            for _ in range(int(rng.integers(0, 3)))
        ]
        frame = _renderer(i, distractors=distractors).render(
            0.0, np.array([0.0, 0.0, height]), *attitude, rover
        )
        got, want = fast.detect_with_verdict(frame), whole.detect_with_verdict(frame)
        assert got == want, f"frame {i}"
        verdicts.add(want[1])
    assert {Verdict.FOUND, Verdict.AT_BORDER, Verdict.NO_RED} <= verdicts
