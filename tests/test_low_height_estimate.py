"""The last metre over the pad: the height the estimate and the controller work from.

Found by the field campaign's unsafe runs (docs/campaigns.md): touchdowns 0.5 m off
the pad's centre and 0.8-0.9 m/s into it. The baro had drifted 0.2 m in the last
1.5 s, after the pad had grown too large for the height-bias filter; the homography
scales with the height, so the pad's offset read 25 % short as well; and a height read
0.2 m low makes the ground-effect compensation take a quarter of the thrust away. Every
estimate a broadcast refreshed also carried the raw baro height, not the smoothed one.
Rendered frames (the emulator's renderer, real OpenCV) where a camera is involved.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from companion.control.ground_effect import ground_effect_factor
from companion.control.landing_controller import ControllerConfig
from companion.estimation.camera_geometry import Attitude, CameraIntrinsics, MountedCamera
from companion.estimation.cooperative_estimator import CooperativeEstimator
from companion.estimation.ground_homography import ground_homography, outline_area_on_ground
from companion.estimation.truth import TruthEstimator
from companion.estimation.vision_estimator import VisionEstimator, VisionEstimatorConfig
from companion.messages import FlightMode, LandingFlag, RoverState, VehicleTelemetry
from companion.pipeline import CycleInputs, LandingPipeline, PipelineConfig
from companion.sensing.red_target_detector import RedTargetDetector
from emulator.camera_renderer import TARGET_DIAMETER_M, CameraRenderer
from emulator.fast_runner import run_fast
from emulator.realism import FIELD
from emulator.scenario import CameraSpec, DisturbanceSpec, RoverSpec, StraightPath
from emulator.scenario_loader import load_scenario

REPO = Path(__file__).resolve().parent.parent

CAMERA = CameraSpec()
ROVER = RoverSpec(path=StraightPath())
PAD_TOP = ROVER.pad_height_m
PAD_AREA = math.pi * (TARGET_DIAMETER_M / 2.0) ** 2


def _camera() -> MountedCamera:
    intrinsics = CameraIntrinsics(CAMERA.width_px, CAMERA.height_px, CAMERA.hfov_deg)
    return MountedCamera(intrinsics, CAMERA.tilt_deg)


def _frame(height_m: float, ahead_m: float, t_s: float = 0.0):
    uav = np.array([0.0, 0.0, PAD_TOP + height_m])
    rover = RoverState(t_s, (ahead_m, 0.0, PAD_TOP), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    renderer = CameraRenderer(CAMERA, DisturbanceSpec(), ROVER, np.random.default_rng(1))
    return renderer.render(t_s, uav, 0.0, 0.0, 0.0, rover)


def _telemetry(t_s: float, reported_height_m: float, vz: float = 0.0) -> VehicleTelemetry:
    return VehicleTelemetry(t_s, (0.0, 0.0, PAD_TOP + reported_height_m), (0.0, 0.0, vz), 0, 0, 0)


def test_an_outline_maps_to_its_exact_ground_area_at_any_size():
    """A disc's outline projected into the camera and mapped back: the disc's area."""
    camera, height = _camera(), 0.5
    g = ground_homography(height, Attitude(0.0, 0.0, 0.0), camera, (320.0, 400.0))
    assert g is not None
    inverse = np.linalg.inv(g)
    angles = np.linspace(0.0, 2.0 * math.pi, 200, endpoint=False)
    ring = np.column_stack([0.45 + 0.25 * np.cos(angles), 0.25 * np.sin(angles), np.ones(200)])
    pixels = ring @ inverse.T
    pixels = pixels[:, :2] / pixels[:, 2:]
    area = outline_area_on_ground(g, pixels)
    assert area == pytest.approx(PAD_AREA, rel=1e-3)
    assert np.ptp(pixels[:, 0]) > 150.0  # a blob far past the Jacobian's 60 px of radius


@pytest.mark.parametrize("reported_error_m", [-0.15, 0.15])
def test_the_pad_close_under_the_uav_still_measures_the_baros_error(reported_error_m):
    """0.6 m over the pad the disc is 100+ px across; the baro reads 0.15 m off. The outline's
    ground area says so, and the height-bias filter learns it (it stopped at 60 px before)."""
    true_height, ahead = 0.6, 0.5
    config = VisionEstimatorConfig(camera=_camera(), pad_height_m=PAD_TOP, height_smoothing_s=0.0)
    estimator = VisionEstimator(config, RedTargetDetector())
    frame = _frame(true_height, ahead)
    for i in range(30):
        t = 0.05 * i
        telemetry = _telemetry(t, true_height + reported_error_m)
        estimate = estimator.update(telemetry, dataclasses.replace(frame, t_s=t), None)
    fix = estimator.last_fix
    assert fix is not None and fix.outline_sized
    assert math.sqrt(fix.area_ratio) == pytest.approx(1.0, abs=0.03)  # at the corrected height
    assert estimator.height_bias.bias_m == pytest.approx(reported_error_m, abs=0.03)
    assert estimate is not None
    assert -estimate.rel_position_m[2] == pytest.approx(true_height, abs=0.03)
    assert estimate.rel_position_m[0] == pytest.approx(ahead, abs=0.03)


def test_an_estimate_a_broadcast_refreshed_has_the_smoothed_height():
    """The baro's 0.1 m sample noise: smoothed in the cycle's estimate, and in the one the
    rover's broadcast makes again within the same cycle (it was the raw height there)."""
    rng = np.random.default_rng(0)
    config = VisionEstimatorConfig(camera=_camera(), pad_height_m=PAD_TOP)
    estimator = CooperativeEstimator(config, RedTargetDetector())
    estimator.update(_telemetry(0.0, 2.0), _frame(2.0, 2.5), None)
    heights = []
    for i in range(1, 200):
        t = 0.02 * i
        telemetry = _telemetry(t, 2.0 + rng.normal(0.0, 0.1))
        rover = RoverState(t, (2.5, 0.0, PAD_TOP), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
        estimate = estimator.update(telemetry, None, rover)
        assert estimate is not None
        heights.append(-estimate.rel_position_m[2])
    spread = float(np.std(heights[50:]))
    assert spread < 0.03  # the raw baro: 0.1


def test_the_spool_down_starts_below_what_ground_effect_can_lift():
    """Floating 5 cm up, ground effect gives up to 4/3 of the lift: spooled down from its
    last thrust the UAV rose 0.1-0.3 m first (the field campaign's road at 8 m/s, seed 9,
    then flew off the pad and back onto it). It starts at the last thrust over 4/3."""
    controller = ControllerConfig(rotor_radius_m=0.12)
    pipeline = LandingPipeline(PipelineConfig(uav_id=1, controller=controller), TruthEstimator())
    rover = RoverState(0.0, (0.0, 0.0, PAD_TOP), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    flag = LandingFlag(0.0, True, 1, (1,))
    last = spool = None
    for i in range(100):  # standing still 5 cm up: sensed as resting after 0.2 s
        t = 0.02 * i
        telemetry = VehicleTelemetry(t, (0.0, 0.0, PAD_TOP + 0.05), (0, 0, 0), 0, 0, 0)
        out = pipeline.step(CycleInputs(telemetry, flag, None, dataclasses.replace(rover, t_s=t)))
        if out.mode is FlightMode.LANDED:
            spool = out.setpoint
            break
        last = out.setpoint
    assert spool is not None and last is not None
    assert spool.thrust == pytest.approx(last.thrust / ground_effect_factor(0.12, 0.0), rel=0.03)


def _spooling_pipeline() -> tuple[LandingPipeline, float, RoverState, LandingFlag]:
    """A pipeline floating 5 cm up that has just sensed a rest; and its last LAND thrust."""
    controller = ControllerConfig(rotor_radius_m=0.12)
    pipeline = LandingPipeline(PipelineConfig(uav_id=1, controller=controller), TruthEstimator())
    rover = RoverState(0.0, (0.0, 0.0, PAD_TOP), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    flag = LandingFlag(0.0, True, 1, (1,))
    last = None
    for i in range(100):
        t = 0.02 * i
        telemetry = VehicleTelemetry(t, (0.0, 0.0, PAD_TOP + 0.05), (0, 0, 0), 0, 0, 0)
        out = pipeline.step(CycleInputs(telemetry, flag, None, dataclasses.replace(rover, t_s=t)))
        if out.mode is FlightMode.LANDED:
            assert last is not None
            return pipeline, last.thrust, rover, flag
        last = out.setpoint
    raise AssertionError("no rest sensed")


@pytest.mark.parametrize(
    ("sink_mps", "caught"), [(0.0, False), (0.15, False), (0.3, True), (0.5, True), (2.0, True)]
)
def test_a_spool_down_that_finds_the_uav_falling_catches_it(sink_mps, caught):
    """The rest was a float (the field's unmeasured baro drift under the last decimetres): the
    spool-down's 3/4 thrust dropped it 6 cm at 0.6 m/s. Sinking past ``spool_catch_mps`` the
    thrust rises toward the one it rested on, by the excess speed; a UAV that does not sink
    (on the pad, or only the velocity's noise) is spooled down as before."""
    pipeline, rest_thrust, rover, flag = _spooling_pipeline()
    cfg = pipeline.config
    t = 2.5
    telemetry = VehicleTelemetry(t, (0.0, 0.0, PAD_TOP + 0.04), (0, 0, -sink_mps), 0, 0, 0)
    out = pipeline.step(CycleInputs(telemetry, flag, None, dataclasses.replace(rover, t_s=t)))
    assert out.mode is FlightMode.LANDED and out.setpoint is not None
    ramp_start = rest_thrust / ground_effect_factor(0.12, 0.0)
    if not caught:
        assert out.setpoint.thrust <= ramp_start + 1e-9
        return
    excess = sink_mps - cfg.spool_catch_mps
    scale = min(cfg.spool_catch_max, 1.0 + cfg.spool_catch_gain_s_per_m * excess)
    assert out.setpoint.thrust == pytest.approx(rest_thrust * scale)
    assert out.setpoint.thrust > ramp_start


def test_the_float_that_was_read_as_a_rest_comes_down_softly():
    """The route staircase at 5 m/s, field profile, seed 0: the height read 5 cm high under
    the last decimetres, the UAV hovered 6 cm over the pad in ground effect, the rest test
    took it for the touchdown, and the spool-down dropped it onto the pad at 0.63 m/s."""
    scenario = load_scenario(REPO / "scenarios/field-staircase-5mps-route.toml")
    result, trace = run_fast(scenario)
    (uav,) = result.uavs
    assert uav.outcome == "landed"
    reasons = [t.reason for t in trace.uavs[1].transitions]
    assert "touchdown: the descent stopped on the pad" in reasons  # the rest, not PX4's word
    assert uav.touchdown_rel_speed_mps is not None and uav.touchdown_rel_speed_mps < 0.4


def test_a_uav_on_the_pad_whose_autopilot_reads_it_rising_still_rests():
    """Fig. 6e, field profile, seed 7: on the pad, the autopilot's vertical speed read
    +0.1 m/s (its bias, 2σ of SPEC §5.6's 0.05 m/s). With a rest band of ±0.1 the rest was
    never sensed; the descent flown on against the pad lifted it off in hops over the
    ground effect, and the rover's corner slid it off the pad (``off_pad``)."""
    scenario = dataclasses.replace(
        load_scenario(REPO / "scenarios/paper-6e-staircase.toml"), realism=FIELD, seed=7
    )
    result, trace = run_fast(scenario)
    (uav,) = result.uavs
    assert uav.outcome == "landed" and not uav.unsafe
    reasons = [t.reason for t in trace.uavs[1].transitions]
    assert "touchdown: the descent stopped on the pad" in reasons
