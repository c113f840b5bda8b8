"""A disc the frame's edge cuts still gives the pad's centre: the arc fitted on the ground.

Rendered frames (the emulator's renderer, real OpenCV): a UAV 0.6 m over a pad
just ahead of it sees only the far part of the disc — the forward-tilted camera's
lowest ray is 8° short of straight down — and the paper's detector refuses the
cut blob as a whole disc. The estimator fits the known disc to the arc instead.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.estimation.camera_geometry import CameraIntrinsics, MountedCamera
from companion.estimation.clipped_disc import ClippedDiscRules, accepts, fit_known_circle
from companion.estimation.vision_estimator import VisionEstimator, VisionEstimatorConfig
from companion.messages import RoverState, VehicleTelemetry
from companion.sensing.red_target_detector import RedTargetDetector, Verdict
from emulator.camera_renderer import TARGET_DIAMETER_M, CameraRenderer
from emulator.scenario import CameraSpec, DisturbanceSpec, RoverSpec, StraightPath

RADIUS = TARGET_DIAMETER_M / 2.0
CAMERA = CameraSpec()
ROVER = RoverSpec(path=StraightPath())
PAD_TOP = ROVER.pad_height_m


def _arc(centre, radius, start_deg, span_deg, n=40):
    a = np.radians(np.linspace(start_deg, start_deg + span_deg, n))
    return np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)])


def test_a_circle_of_known_radius_is_fixed_by_its_far_arc():
    rng = np.random.default_rng(0)
    points = _arc((0.3, -0.1), RADIUS, -60.0, 140.0) + rng.normal(0.0, 0.003, (40, 2))
    fit = fit_known_circle(points, RADIUS)
    assert fit is not None
    assert fit.centre_xy == pytest.approx((0.3, -0.1), abs=0.01)
    assert fit.arc_deg == pytest.approx(140.0, abs=5.0)
    assert accepts(fit, RADIUS, ClippedDiscRules())


def test_short_arcs_and_circles_of_another_size_are_not_the_disc():
    rules = ClippedDiscRules()
    short = fit_known_circle(_arc((0.0, 0.0), RADIUS, 0.0, 60.0), RADIUS)
    assert short is not None and not accepts(short, RADIUS, rules)
    bigger = fit_known_circle(_arc((0.0, 0.0), 0.5, 0.0, 180.0), RADIUS)
    assert bigger is not None and not accepts(bigger, RADIUS, rules)  # a red roof's corner


def _scene(height_m: float, ahead_m: float, reported_height_m: float | None = None):
    """A rendered frame with the pad ``ahead_m`` in front of a level UAV ``height_m`` above it."""
    uav = np.array([0.0, 0.0, PAD_TOP + height_m])
    rover = RoverState(0.0, (ahead_m, 0.05, PAD_TOP), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    renderer = CameraRenderer(CAMERA, DisturbanceSpec(), ROVER, np.random.default_rng(1))
    frame = renderer.render(0.0, uav, 0.0, 0.0, 0.0, rover)
    reported = PAD_TOP + (height_m if reported_height_m is None else reported_height_m)
    telemetry = VehicleTelemetry(0.0, (0.0, 0.0, reported), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
    return frame, telemetry, (ahead_m, 0.05)


def _estimator() -> VisionEstimator:
    intrinsics = CameraIntrinsics(CAMERA.width_px, CAMERA.height_px, CAMERA.hfov_deg)
    camera = MountedCamera(intrinsics, CAMERA.tilt_deg)
    config = VisionEstimatorConfig(camera=camera, pad_height_m=PAD_TOP, height_smoothing_s=0.0)
    return VisionEstimator(config, RedTargetDetector())


def _clipped_fix(height_m: float, ahead_m: float, reported_height_m: float | None = None):
    frame, telemetry, truth = _scene(height_m, ahead_m, reported_height_m)
    detector = RedTargetDetector()
    assert detector.detect_with_verdict(frame)[1] is Verdict.AT_BORDER  # the paper's: no fix
    (detection,) = detector.detect_candidates(frame)
    assert detection.clipped
    estimator = _estimator()
    estimator.history.append(telemetry)
    assert estimator.ground_fix(detection, 0.0) is None  # a cut disc never starts a track
    estimator.kalman.initialise(truth)
    return estimator.ground_fix(detection, 0.0), truth


@pytest.mark.parametrize(("height_m", "ahead_m"), [(0.6, 0.05), (0.4, 0.1), (1.0, 0.2)])
def test_a_cut_disc_on_a_rendered_frame_gives_the_pads_centre(height_m, ahead_m):
    fix, truth = _clipped_fix(height_m, ahead_m)
    assert fix is not None
    assert fix.xy_m == pytest.approx(truth, abs=0.03)
    assert math.sqrt(fix.area_ratio) == pytest.approx(1.0, abs=0.08)  # the height is right


def test_the_arcs_radius_measures_the_autopilots_height_error():
    """The baro reads 0.15 m high: the arc looks 1.25× the disc (what ``height_bias`` learns
    from), and the centre comes out at the arc's own scale."""
    fix, truth = _clipped_fix(0.6, 0.05, reported_height_m=0.75)
    assert fix is not None
    assert math.sqrt(fix.area_ratio) == pytest.approx(0.75 / 0.6, abs=0.08)
    assert fix.xy_m == pytest.approx(truth, abs=0.03)  # the centre at the arc's own scale


def test_centimetres_over_the_pad_the_prediction_flies_not_the_arc():
    frame, telemetry, truth = _scene(0.15, 0.05)
    candidates = RedTargetDetector().detect_candidates(frame)
    estimator = _estimator()
    estimator.history.append(telemetry)
    estimator.kalman.initialise(truth)
    assert all(estimator.ground_fix(d, 0.0) is None for d in candidates if d.clipped)
