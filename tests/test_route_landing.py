"""Issue 15.4 end to end: the staircase's corners in the field profile, with the route policy.

Fast mode, cooperative estimator, field profile, 2 m/s gusts, the field campaign's
staircase (30 m steps, 10 m wide, 5 m corners). At 4 and 5 m/s (0.33 and 0.51 g in the
corners) every seed lands, on a straight leg, within the campaign's 60 s (docs/campaigns.md);
at 6-8 m/s (0.73-1.30 g) nothing unsafe happens, and a UAV that did not land says why.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from companion.control.error_state import CloseTrack, GlideCone, Station, reference_offset
from companion.control.landing_controller import ControllerConfig, SdreLandingController
from companion.estimation.truth import TruthEstimator
from companion.messages import FlightMode, LandingFlag, RoverState, TargetEstimate, VehicleTelemetry
from companion.pipeline import CycleInputs, LandingPipeline, PipelineConfig
from emulator.fast_runner import run_fast
from emulator.rover_motion import RoverMotion
from emulator.scenario_loader import load_scenario
from rover_link.messages import LandingWindow

REPO = Path(__file__).resolve().parents[1]
SCENARIO = load_scenario(REPO / "scenarios/field-staircase-5mps-route.toml")
SEEDS = range(3)
"""Seeds 0-5 were flown when this was built (docs/campaigns.md; the campaign flies 21);
CI flies 0-2, to keep its 20 minutes (these run with the real-time tests, alone)."""


def _at(speed_mps: float, seed: int, max_time_s: float | None = None):
    rover = dataclasses.replace(SCENARIO.rover, speed_mps=speed_mps)
    scenario = dataclasses.replace(SCENARIO, seed=seed, rover=rover)
    if max_time_s is not None:
        scenario = dataclasses.replace(scenario, max_time_s=max_time_s)
    return scenario, run_fast(scenario)


@pytest.mark.slow
@pytest.mark.parametrize("speed_mps", [4.0, 5.0])
@pytest.mark.parametrize("seed", SEEDS)
def test_the_staircase_lands_on_a_straight_leg_at_the_speeds_its_corners_allow(speed_mps, seed):
    scenario, (result, trace) = _at(speed_mps, seed)
    (uav,) = result.uavs
    assert result.unsafe == 0, (uav.outcome, uav.reason)
    assert uav.outcome == "landed", (uav.outcome, uav.reason)
    assert uav.time_to_land_s is not None and uav.time_to_land_s < 60.0  # the campaign's
    contact = trace.uavs[1].contact
    assert contact is not None
    motion = RoverMotion(scenario.rover)
    assert motion.path.curvature(motion.distance_at(contact.t_s)) == 0.0  # not in a corner


@pytest.mark.slow
@pytest.mark.parametrize("speed_mps", [6.0, 7.0, 8.0])
@pytest.mark.parametrize("seed", SEEDS)
def test_faster_than_its_corners_allow_nothing_unsafe_and_the_result_says_why(speed_mps, seed):
    """In the campaign's 60 s: a landing, or an outcome whose reason names the window."""
    _, (result, _) = _at(speed_mps, seed, max_time_s=60.0)
    (uav,) = result.uavs
    assert result.unsafe == 0, (uav.outcome, uav.reason)
    if uav.outcome != "landed":
        assert uav.outcome in ("aborted", "timeout")
        assert any(why in uav.reason for why in ("window", "straight", "go-around")), uav.reason


def _z_error_waiting_close(wait_low: bool) -> float:
    """The cleared UAV, 5 m over the pad and flagged unsafe, after 2 s of close tracking."""
    controller = SdreLandingController(ControllerConfig(), Station())
    command = None
    for i in range(100):
        t = 0.02 * i
        telemetry = VehicleTelemetry(t, (0.0, 0.0, 5.4), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
        estimate = TargetEstimate(t, "test", (0.2, 0.0, -5.0), (0, 0, 0), (0, 0, 0), 0.0, 0.0)
        command, _ = controller.step(FlightMode.HOVER_TRACK, telemetry, estimate, True, wait_low)
    assert command is not None
    return command.error_state[4]


def test_with_a_known_window_the_cleared_uav_waits_out_a_corner_coming_down():
    """With a window "unsafe" is a corner that ends: the UAV comes down to the close track's
    lowest (1 m) while it waits, the reference running ahead of it as far as it may
    (``DescentLimits.max_lead_m``); without one it holds the height the flag found it at."""
    assert CloseTrack().min_height_m == 1.0
    assert _z_error_waiting_close(True) == pytest.approx(-0.15, abs=0.01)
    assert _z_error_waiting_close(False) == pytest.approx(0.0, abs=0.01)


@pytest.mark.parametrize(
    ("window", "z_error_m"),
    [(LandingWindow(0.0, 1.5, 4.0), -0.15), (None, 0.0)],
)
def test_the_pipeline_waits_low_only_for_a_corner_the_rover_knows_of(window, z_error_m):
    """Cleared, the rover unsafe: with its window the UAV comes down toward 1 m as it waits,
    with none (an older rover, another policy) it holds the height the flag found it at."""
    pipeline = LandingPipeline(PipelineConfig(uav_id=1), TruthEstimator())
    command = None
    for i in range(100):
        t = 0.02 * i
        telemetry = VehicleTelemetry(t, (-0.2, 0.0, 5.4), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
        rover = RoverState(t, (0.0, 0.0, 0.4), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
        flag = LandingFlag(t, False, 1, (1,), window=window)
        out = pipeline.step(CycleInputs(telemetry, flag, None, rover))
        assert out.mode is FlightMode.HOVER_TRACK
        command = out.command
    assert command is not None
    assert command.error_state[4] == pytest.approx(z_error_m, abs=0.01)


@pytest.mark.parametrize(("straight_left_s", "lookahead_s"), [(4.0, 0.5), (30.0, 1.0), (None, 1.0)])
def test_on_a_short_leg_the_descent_waits_less_for_the_closing_to_end(straight_left_s, lookahead_s):
    """1.5 m behind the pad at 1 m, closing at 1 m/s: the glide cone's target counts the
    closing speed for half a second on a 4 s leg, the whole second on a long road."""
    cone = GlideCone()
    estimate = TargetEstimate(0.0, "test", (1.5, 0.0, -1.0), (-1.0, 0.0, 0.0), (0, 0, 0), 0, 0)
    _, _, target = reference_offset(
        FlightMode.LAND, estimate, Station(), cone, 5.0, None, straight_left_s
    )
    assert target == pytest.approx(cone.cone_slope * (1.5 + lookahead_s - cone.capture_radius_m))
