"""The vision estimator follows a moving pad from projected pixels, late frames and all.

The input is real geometry: a rover drives a straight line, a UAV chases it
with a wobbling attitude, and the detector below projects the true pad
centre into the image with the UAV's true pose at the frame's capture time
(plus pixel noise) — what a perfect red-blob detector would report. The
estimator gets that pixel, the telemetry of the current cycle, and nothing
else.
"""

import math

import numpy as np
import pytest

from companion.estimation.camera_geometry import Attitude, MountedCamera, world_offset_to_pixel
from companion.estimation.vision_estimator import (
    TelemetryHistory,
    VisionEstimator,
    VisionEstimatorConfig,
)
from companion.messages import CameraFrame, Detection, RoverState, VehicleTelemetry
from companion.pipeline import CycleInputs, LandingPipeline, PipelineConfig

PAD_HEIGHT_M = 0.4
CYCLE_S = 0.02  # telemetry and estimator at 50 Hz
FRAME_S = 1.0 / 30.0  # camera at 30 Hz


class Chase:
    """A rover on a straight line and a UAV following ~8 m behind, 10 m up, wobbling."""

    def __init__(self, speed_mps=2.0, heading_deg=30.0, wobble=1.0):
        self.heading = math.radians(heading_deg)
        self.rover_v = speed_mps * np.array([math.cos(self.heading), math.sin(self.heading)])
        self.wobble = wobble

    def rover_xy(self, t):
        return np.array([5.0, -2.0]) + self.rover_v * t

    def uav(self, t):
        """Position and velocity; the offset in the rover frame breathes, so the UAV accelerates."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        ox, oy = -8.0 + 2.0 * math.sin(0.4 * t), 1.5 * math.sin(0.6 * t)
        dox, doy = 0.8 * math.cos(0.4 * t), 0.9 * math.cos(0.6 * t)
        p = self.rover_xy(t) + np.array([c * ox - s * oy, s * ox + c * oy])
        v = self.rover_v + np.array([c * dox - s * doy, s * dox + c * doy])
        return np.array([p[0], p[1], 10.0 - 0.2 * t]), np.array([v[0], v[1], -0.2])

    def attitude(self, t):
        w = self.wobble  # roll up to 60°/s: a 50 ms timing error would cost ~0.5 m
        return Attitude(
            w * 0.15 * math.sin(2 * math.pi * t),
            0.1 + w * 0.1 * math.sin(2 * math.pi * 0.7 * t),
            self.heading + 0.1 * math.sin(0.5 * t),
        )

    def telemetry(self, t):
        p, v = self.uav(t)
        a = self.attitude(t)
        return VehicleTelemetry(t, tuple(p), tuple(v), a.roll_rad, a.pitch_rad, a.yaw_rad)

    def rel_truth(self, t):
        p, v = self.uav(t)
        r = self.rover_xy(t)
        rel_p = np.array([r[0] - p[0], r[1] - p[1], PAD_HEIGHT_M - p[2]])
        return rel_p, np.array([self.rover_v[0] - v[0], self.rover_v[1] - v[1], -v[2]])

    def rover_state(self, t):
        r = self.rover_xy(t)
        return RoverState(
            t,
            (r[0], r[1], PAD_HEIGHT_M),
            (self.rover_v[0], self.rover_v[1], 0.0),
            (0.0, 0.0, 0.0),
            self.heading,
            0.0,
        )


class ProjectingDetector:
    """Reports the pixel of the true pad centre at the frame's capture time, with noise."""

    def __init__(self, chase, camera, noise_px=0.0, seed=0):
        self.chase, self.camera, self.noise_px = chase, camera, noise_px
        self.rng = np.random.default_rng(seed)
        self.hidden = False

    def detect(self, frame):
        t = frame.t_s
        rel_p, _ = self.chase.rel_truth(t)
        pixel = world_offset_to_pixel(rel_p, self.chase.attitude(t), self.camera)
        intr = self.camera.intrinsics
        inside = (
            pixel is not None and 0 <= pixel[0] <= intr.width_px and 0 <= pixel[1] <= intr.height_px
        )
        assert inside, "the synthetic chase keeps the pad in view"
        if self.hidden:
            return Detection(t, False)
        noisy = (
            pixel[0] + self.rng.normal(0.0, self.noise_px),
            pixel[1] + self.rng.normal(0.0, self.noise_px),
        )
        return Detection(t, True, noisy)  # a centroid only: no size for the estimator to check


def fly(estimator, chase, duration_s, latency_s=0.05, t0_s=0.0, rover=False, frames=True):
    """Run the 50 Hz loop; a frame captured at j/30 s arrives at the first cycle ≥ latency later."""
    image = np.zeros((4, 4, 3), np.uint8)
    out = []
    next_frame = math.ceil(t0_s / FRAME_S - 1e-9)
    for k in range(round(t0_s / CYCLE_S), round((t0_s + duration_s) / CYCLE_S) + 1):
        t = k * CYCLE_S
        frame = None
        if frames and next_frame * FRAME_S + latency_s <= t + 1e-9:
            frame = CameraFrame(next_frame * FRAME_S, image, seq=next_frame)
            next_frame += 1
        rover_state = chase.rover_state(t) if rover else None
        out.append((t, estimator.update(chase.telemetry(t), frame, rover_state)))
    return out


def errors_after(chase, outputs, settle_s):
    pos, vel = [], []
    for t, est in outputs:
        if t < settle_s:
            continue
        rel_p, rel_v = chase.rel_truth(t)
        pos.append(np.linalg.norm(np.array(est.rel_position_m) - rel_p))
        vel.append(np.linalg.norm(np.array(est.rel_velocity_mps) - rel_v))
    return np.array(pos), np.array(vel)


def make(chase, noise_px=0.0, **config):
    camera = MountedCamera()
    detector = ProjectingDetector(chase, camera, noise_px)
    cfg = VisionEstimatorConfig(camera=camera, pad_height_m=PAD_HEIGHT_M, **config)
    return VisionEstimator(cfg, detector), detector


def test_is_a_target_estimator_and_says_nothing_before_the_first_detection():
    chase = Chase()
    estimator, detector = make(chase)
    assert estimator.source == "vision"
    assert estimator.update(chase.telemetry(0.0), None, None) is None
    detector.hidden = True
    frame = CameraFrame(0.0, np.zeros((4, 4, 3), np.uint8))
    assert estimator.update(chase.telemetry(0.02), frame, None) is None
    assert estimator.last_detection is not None and not estimator.last_detection.found


@pytest.mark.parametrize("latency_s", [0.0, 0.05, 0.09], ids=["on-time", "50ms-late", "90ms-late"])
def test_noise_free_pixels_give_the_true_relative_state_despite_late_frames(latency_s):
    chase = Chase()
    estimator, _ = make(chase)
    out = fly(estimator, chase, 8.0, latency_s)
    pos, vel = errors_after(chase, out, 3.0)
    # Attitude at capture, not at arrival: with the current attitude the error would be ~0.5 m.
    assert pos.max() < 0.02
    assert vel.max() < 0.05
    assert all(est.valid for t, est in out if t > latency_s + 0.05)


def test_converges_to_truth_from_noisy_pixels():
    chase = Chase()
    estimator, _ = make(chase, noise_px=1.0)
    out = fly(estimator, chase, 12.0)
    pos, vel = errors_after(chase, out, 4.0)
    assert np.sqrt(np.mean(pos**2)) < 0.06
    assert pos.max() < 0.15
    assert np.sqrt(np.mean(vel**2)) < 0.2
    _, last = out[-1]
    p, v = chase.uav(out[-1][0])
    assert last.rel_position_m[2] == pytest.approx(PAD_HEIGHT_M - p[2])  # z from telemetry
    assert last.rel_velocity_mps[2] == pytest.approx(-v[2])
    # Straight rover: the learned acceleration is noise, and small.
    assert last.rover_acceleration_mps2[2] == 0.0
    assert math.hypot(*last.rover_acceleration_mps2[:2]) < 0.3
    cov = estimator.covariance
    assert cov.shape == (4, 4) and np.all(np.linalg.eigvalsh(cov) > 0)
    assert np.sqrt(cov[0, 0]) < 0.1


def test_heading_follows_a_rover_at_2_mps_along_30_degrees():
    chase = Chase(speed_mps=2.0, heading_deg=30.0)
    estimator, _ = make(chase, noise_px=1.0)
    out = fly(estimator, chase, 10.0)
    headings = [math.degrees(est.rover_heading_rad) for t, est in out if t > 3.0]
    assert max(abs(h - 30.0) for h in headings) < 7.0
    assert abs(np.mean(headings) - 30.0) < 1.0
    rates = np.array([est.rover_yaw_rate_radps for t, est in out if t > 3.0])
    # The velocity it reads comes from the filter that also learns the rover's
    # acceleration, a little noisier than a constant-velocity one (peak 6°, ~6°/s RMS).
    assert np.sqrt(np.mean(rates**2)) < 0.15


def test_a_standing_rover_keeps_the_heading_the_uav_first_saw_it_with():
    chase = Chase(speed_mps=0.0, heading_deg=-120.0)
    estimator, _ = make(chase, noise_px=1.0)
    out = fly(estimator, chase, 6.0)
    first_yaw = chase.attitude(0.0).yaw_rad
    for t, est in out:
        if est is not None and t > 2.0:
            assert est.rover_heading_rad == pytest.approx(first_yaw, abs=math.radians(5.0))
            assert est.rover_yaw_rate_radps == 0.0


def test_goes_invalid_max_age_after_the_last_detection_and_keeps_predicting():
    chase = Chase()
    estimator, detector = make(chase, noise_px=0.5, max_age_s=1.5)
    fly(estimator, chase, 4.0)
    detector.hidden = True
    lost = fly(estimator, chase, 2.5, t0_s=4.02)
    last_capture = estimator.last_fix.t_s
    for t, est in lost:
        assert est is not None
        assert est.valid == (t - last_capture < 1.5)
    assert not lost[-1][1].valid
    # Predicted through the gap with the UAV's own motion known: still roughly right.
    pos, _ = errors_after(chase, lost, 0.0)
    assert pos[: int(1.0 / CYCLE_S)].max() < 0.2
    detector.hidden = False
    back = fly(estimator, chase, 1.0, t0_s=6.54)
    assert back[-1][1].valid
    pos, _ = errors_after(chase, back, 7.0)
    assert pos.max() < 0.15


def test_known_rover_state_supplies_heading_and_acceleration_only_when_enabled():
    chase = Chase(speed_mps=2.0, heading_deg=30.0)
    estimator, _ = make(chase, noise_px=1.0, use_rover_state=True)
    out = fly(estimator, chase, 3.0, rover=True)
    assert out[-1][1].rover_heading_rad == pytest.approx(math.radians(30.0), abs=1e-12)
    ignoring, _ = make(chase, noise_px=1.0)
    first = next(est for _, est in fly(ignoring, chase, 0.2, rover=True) if est is not None)
    assert first.rover_heading_rad == pytest.approx(chase.attitude(0.0).yaw_rad)


def test_telemetry_history_interpolates_across_the_yaw_wrap():
    history = TelemetryHistory(1.0)
    a = VehicleTelemetry(0.0, (0.0, 0.0, 10.0), (1.0, 0.0, 0.0), 0.0, 0.0, math.pi - 0.1)
    b = VehicleTelemetry(0.1, (0.1, 0.0, 10.0), (3.0, 0.0, 0.0), 0.2, 0.0, -math.pi + 0.1)
    history.append(a)
    history.append(b)
    mid = history.at(0.05)
    assert mid.position_m[0] == pytest.approx(0.05)
    assert mid.roll_rad == pytest.approx(0.1)
    assert abs(abs(mid.yaw_rad) - math.pi) < 1e-9  # through ±π, not through 0
    assert history.mean_acceleration(0.0, 0.1) == pytest.approx((20.0, 0.0))
    assert not history.covers(-0.01)


def test_plugs_into_the_landing_pipeline():
    chase = Chase()
    estimator, _ = make(chase, noise_px=0.5)
    pipeline = LandingPipeline(PipelineConfig(uav_id=1), estimator)
    image = np.zeros((4, 4, 3), np.uint8)
    outputs = None
    for k in range(50):
        t = k * CYCLE_S
        frame = CameraFrame(t, image, seq=k) if k % 2 == 0 else None
        outputs = pipeline.step(CycleInputs(chase.telemetry(t), frame=frame))
        assert outputs.detection is estimator.last_detection
    assert outputs.estimate is not None and outputs.estimate.source == "vision"
    assert outputs.estimate.valid and outputs.setpoint is not None
