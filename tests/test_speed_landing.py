"""Issue 15.2: landing on a fast rover — 20 m/s default airframe, 30.6 m/s racing airframe.

Both scenarios start as a car leaves a junction: the UAV hovers 8 m behind and
10 m above the parked rover, follows it while it accelerates (the pad in the
camera's view all the way, so the cooperative estimator learns the rover
frame's rotation), and the rover clears it only once it has driven steady and
straight at full speed. They land in fast mode, ideal and field profile, and
the 20 m/s one in hil (real processes, MAVSDK, the UDP radio). The pieces —
the intercept profile, the lift the drag needs, the observer's bound, the
broadcast fused in the rover's frame, the spool-down's tilt — are checked on
their own below.
"""

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.approach.intercept import (
    GRAVITY_MPS2,
    Airframe,
    InterceptConfig,
    InterceptProfile,
    stopping_acceleration,
)
from companion.control.attitude_mapping import AttitudeLimits, attitude_from_input
from companion.control.disturbance_observer import DisturbanceObserver
from companion.control.error_state import Station
from companion.control.landing_controller import ControllerConfig, SdreLandingController
from companion.estimation.cooperative_estimator import CooperativeKalman
from companion.estimation.truth import TruthEstimator
from companion.messages import FlightMode, TargetEstimate, VehicleTelemetry
from companion.pipeline import CycleInputs, LandingPipeline, PipelineConfig
from emulator.fast_runner import run_fast
from emulator.realism import FIELD
from emulator.scenario_loader import load_scenario
from rover_link.messages import LandingFlag, RoverState

REPO = Path(__file__).resolve().parents[1]
ROAD_20 = REPO / "scenarios" / "straight-20mps.toml"
ROAD_30 = REPO / "scenarios" / "straight-30.6mps-racing.toml"


def _top_speed_since(path: Path) -> tuple[float, float]:
    """The rover's final speed and the time it reaches it (its speed profile's last point)."""
    profile = load_scenario(path).rover.speed_profile
    assert profile is not None
    t_s, speed = profile[-1]
    return speed, t_s


ROADS = [(ROAD_20, 20.0, 0), (ROAD_30, 30.6, 0)]
"""(scenario, the rover's top speed, aborted descents allowed) in the ideal profile."""


@pytest.mark.parametrize(("path", "speed_mps", "max_aborts"), ROADS, ids=["20mps", "30.6mps"])
def test_fast_road_lands_at_full_speed(path, speed_mps, max_aborts):
    _lands_at_full_speed(load_scenario(path), path, speed_mps, max_aborts)


FIELD_ROADS = [(ROAD_20, 20.0, 0), (ROAD_30, 30.6, 1)]
"""The same in the field profile: 30.6 m/s may lose the pad low once (seeds 0 and 3 of 0-3)."""


@pytest.mark.parametrize(("path", "speed_mps", "max_aborts"), FIELD_ROADS, ids=["20mps", "30.6mps"])
def test_fast_road_lands_at_full_speed_in_the_field_profile(path, speed_mps, max_aborts):
    scenario = dataclasses.replace(load_scenario(path), realism=FIELD)
    _lands_at_full_speed(scenario, path, speed_mps, max_aborts)


def _lands_at_full_speed(scenario, path: Path, speed_mps: float, max_aborts: int) -> None:
    assert scenario.estimator == "cooperative"
    top, top_at_s = _top_speed_since(path)
    assert top == speed_mps
    result, trace = run_fast(scenario)
    (uav,) = result.uavs
    assert uav.outcome == "landed", uav.reason
    assert result.unsafe == 0
    assert uav.aborts <= max_aborts
    assert uav.touchdown_error_m < 0.3
    assert uav.touchdown_rel_speed_mps < 0.8
    # Every descent starts, and the touchdown happens, with the rover at full speed.
    # (Descents start from HOVER_TRACK; a LANDED -> LAND is the same descent flown on after a
    # sensed touchdown PX4 did not confirm.)
    lands = [
        t.t_s
        for t in trace.uavs[1].transitions
        if t.to_mode is FlightMode.LAND and t.from_mode is FlightMode.HOVER_TRACK
    ]
    assert len(lands) == 1 + uav.aborts and lands[0] > top_at_s
    assert uav.time_to_land_s is not None and uav.time_to_land_s > top_at_s
    assert uav.time_to_land_s - lands[0] < 15.0  # one descent (and a retry), no search


@pytest.mark.slow  # real time, 40 s: CI runs it on one Python (tests/conftest.py)
@pytest.mark.timeout(150)
def test_hil_lands_at_20mps(tmp_path):
    """The same road through real processes: companion, rover daemon, MAVSDK, UDP radio."""
    out = tmp_path / "hil.json"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "emulator",
            "run",
            str(ROAD_20),
            "--mode",
            "hil",
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=140,
        cwd=REPO,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    result = json.loads(out.read_text())
    assert result["mode"] == "hil" and result["estimator"] == "cooperative"
    (uav,) = result["uavs"]
    assert uav["outcome"] == "landed" and uav["aborts"] == 0 and not uav["unsafe"]
    assert uav["touchdown_error_m"] < 0.3
    assert uav["touchdown_rel_speed_mps"] <= 0.6
    assert uav["time_to_land_s"] > _top_speed_since(ROAD_20)[1]


def _telemetry(t_s: float, velocity=(0.0, 0.0, 0.0)) -> VehicleTelemetry:
    return VehicleTelemetry(
        t_s=t_s,
        position_m=(0.0, 0.0, 10.0),
        velocity_mps=velocity,
        roll_rad=0.0,
        pitch_rad=0.0,
        yaw_rad=0.0,
    )


def _estimate(t_s: float, gap_m: float, closing_mps: float) -> TargetEstimate:
    return TargetEstimate(
        t_s=t_s,
        source="test",
        rel_position_m=(gap_m, 0.0, -9.6),
        rel_velocity_mps=(closing_mps, 0.0, 0.0),
        rover_acceleration_mps2=(0.0, 0.0, 0.0),
        rover_heading_rad=0.0,
        rover_yaw_rate_radps=0.0,
    )


def test_stopping_acceleration_is_the_tilt_disk_along_the_direction():
    forward = np.array([1.0, 0.0])
    # Pacing a 20 m/s rover takes 5 m/s² of the 6.87 a 35° tilt gives: braking has both.
    assert stopping_acceleration(forward, np.array([5.0, 0.0]), 6.87) == pytest.approx(11.87)
    assert stopping_acceleration(-forward, np.array([5.0, 0.0]), 6.87) == pytest.approx(1.87)
    # Sideways need eats into what is left along the direction.
    assert stopping_acceleration(forward, np.array([0.0, 3.0]), 5.0) == pytest.approx(4.0)
    assert stopping_acceleration(forward, np.array([0.0, 6.0]), 5.0) == 0.0


def test_intercept_reference_stays_inside_the_tilt_limit_and_reaches_the_station():
    """A point-mass UAV that flies the reference exactly: tilt respected, station reached."""
    airframe = Airframe(max_tilt_deg=35.0, drag_per_s=0.25)
    profile = InterceptProfile(InterceptConfig(), Station(8.0, 0.0, 9.6), airframe)
    dt, rover_v, gap = 0.02, 20.0, 8.0
    uav_v = 0.0
    limit = GRAVITY_MPS2 * math.tan(math.radians(35.0)) + 1e-9
    engaged_at, ended_at = None, None
    for i in range(3000):
        t = i * dt
        active = profile.update(
            FlightMode.HOVER_TRACK,
            _telemetry(t, (uav_v, 0.0, 0.0)),
            _estimate(t, gap, rover_v - uav_v),
        )
        if active and engaged_at is None:
            engaged_at = t
        if not active and engaged_at is not None:
            ended_at = t
            break
        # The UAV flies the reference: its acceleration is the rover's minus s̈, and the
        # thrust it takes (drag included) must fit in the tilt.
        accel = -float(profile.accel_mps2[0])
        assert abs(accel + airframe.drag_per_s * uav_v) <= limit
        uav_v += accel * dt
        gap += (rover_v - uav_v) * dt
    assert engaged_at == pytest.approx(InterceptConfig().engage_after_s, abs=0.021)
    assert ended_at is not None
    # The min-time intercept from rest with this airframe is 15.8 s (full tilt, then brake).
    assert 15.0 < ended_at < 22.0
    assert abs(gap - 8.0) < 1.0 and abs(rover_v - uav_v) < 1.0


def test_slow_rover_never_engages_the_intercept():
    profile = InterceptProfile(InterceptConfig(), Station(8.0, 0.0, 9.6), Airframe(35.0, 0.25))
    # The paper's starts: at rest 8 m behind a rover at 1–4 m/s; and 30 m behind one.
    for speed in (1.0, 2.0, 3.0, 4.0):
        for gap in (8.0, 30.0):
            assert not profile.update(
                FlightMode.HOVER_TRACK, _telemetry(0.0), _estimate(0.0, gap, speed)
            )
    # A UAV pacing a fast rover at its station does not engage it either.
    for i in range(100):
        t = i * 0.02
        assert not profile.update(
            FlightMode.HOVER_TRACK, _telemetry(t, (20.0, 0.0, 0.0)), _estimate(t, 8.0, 0.0)
        )
    assert profile.engaged_count == 0


def test_intercept_waits_for_a_steadily_fast_rover_and_ends_when_it_is_slow():
    """One noisy estimate does not engage it; an intercept engaged ends on a slow rover."""
    profile = InterceptProfile(InterceptConfig(), Station(8.0, 0.0, 9.6), Airframe(35.0, 0.25))
    # A vision filter's spike: 9 m/s for 0.3 s, then the 2 m/s it really is.
    for i in range(50):
        t = i * 0.02
        speed = 9.0 if t < 0.3 else 2.0
        assert not profile.update(FlightMode.HOVER_TRACK, _telemetry(t), _estimate(t, 8.0, speed))
    # A rover at 20 m/s for the engage time engages it...
    t = 1.0
    while not profile.update(FlightMode.HOVER_TRACK, _telemetry(t), _estimate(t, 8.0, 20.0)):
        t += 0.02
        assert t < 2.0
    assert profile.engaged_count == 1 and t - 1.0 >= InterceptConfig().engage_after_s - 1e-9
    # ... and once the rover is slow it ends, far from the station or not.
    assert not profile.update(
        FlightMode.HOVER_TRACK, _telemetry(t + 0.02), _estimate(t + 0.02, 30.0, 3.0)
    )
    assert not profile.active


def test_feed_forward_drag_gets_lift_before_a_descent():
    """At 20 m/s, 5 m/s² of drag needs 7.1 m/s² of lift at 35°: a descent may take no more."""
    limits = AttitudeLimits(max_tilt_deg=35.0)
    hard_descent = (0.0, 0.0, 9.0, 0.0)  # the z chain asks for almost free fall
    cmd = attitude_from_input(hard_descent, (5.0, 0.0, 0.0), 0.0, 0.0, limits)
    forward = cmd.thrust / limits.hover_thrust * GRAVITY_MPS2 * math.sin(cmd.pitch_rad)
    assert forward == pytest.approx(5.0, rel=0.02)
    # At low speed nothing changes: the paper's floor of 0.2 g still rules.
    slow = attitude_from_input(hard_descent, (0.5, 0.0, 0.0), 0.0, 0.0, limits)
    assert slow.thrust == pytest.approx(
        max(limits.min_thrust, 0.2 / (math.cos(slow.pitch_rad)) * limits.hover_thrust), rel=1e-6
    )


def test_observer_bound_holds_the_drag_of_a_20mps_rover():
    """Pacing 20 m/s with the thrust of a hover: the observer must learn all 5 m/s² of drag."""
    drag, speed = 0.25, 20.0
    controller = SdreLandingController(ControllerConfig(), Station())
    default = DisturbanceObserver(1.0)
    for i in range(300):
        t = i * 0.02
        # Level, hover thrust, velocity constant: drag is what decelerates it, all unexplained.
        measured = np.array([speed - drag * speed * t, 0.0, 0.0])
        for observer in (controller.observer, default):
            observer.update(t, measured, (0.0, 0.0, 0.0), 0.5, 0.5)
    assert controller.observer.estimate_mps2[0] == pytest.approx(-drag * speed, rel=0.02)
    # The old 4 m/s² bound left 1 m/s² to a position error (2 m behind the pad, for ever).
    assert math.hypot(*default.estimate_mps2) == pytest.approx(4.0)


def test_cooperative_filter_learns_the_rover_frames_rotation_from_camera_fixes():
    """A rover at 20 m/s broadcasting in axes turned 5°; a UAV pacing it sees the pad."""
    delta = math.radians(5.0)
    kalman = CooperativeKalman()
    rng = np.random.default_rng(1)
    rover_v = np.array([20.0, 0.0])
    uav_v = np.array([19.0, 0.0])  # closing at 1 m/s from 10 m behind
    broadcast = (
        math.cos(delta) * rover_v[0] + math.sin(delta) * rover_v[1],
        -math.sin(delta) * rover_v[0] + math.cos(delta) * rover_v[1],
    )
    rel = np.array([10.0, 0.0])
    dt = 1.0 / 30.0
    for i in range(90):
        fix = tuple(rel + rng.normal(0.0, 0.05, 2))
        if i == 0:
            kalman.initialise(fix, np.eye(2) * 0.05**2, (1.0, 0.0))
        else:
            kalman.predict(dt, (0.0, 0.0))
            kalman.update(fix, np.eye(2) * 0.05**2)
        kalman.update_broadcast_velocity(broadcast, (uav_v[0], uav_v[1]))
        rel = rel + (rover_v - uav_v) * dt
    assert math.degrees(kalman.rotation_rad) == pytest.approx(5.0, abs=0.5)
    assert kalman.velocity_xy == pytest.approx(rover_v - uav_v, abs=0.05)


def test_spool_down_after_a_sensed_touchdown_keeps_the_pacing_tilt():
    """Over a 20 m/s rover the thrust ramps to idle at the tilt that kept pace, not level.

    Levelled while still floating a few cm up in ground effect, the UAV braked on its drag
    (5 m/s²) and met the pad 1.67 m/s slower than it moved (field, 20 m/s road).
    """
    pipeline = LandingPipeline(PipelineConfig(uav_id=1), TruthEstimator())
    rover = RoverState(0.0, (2.0, 0.0, 0.4), (20.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    flag = LandingFlag(0.0, False, 1)  # cleared, not yet safe: it paces close behind
    last, x, v = None, 0.0, 20.0
    for i in range(300):  # a point mass with the default airframe's drag, pacing 2 m behind
        t = i * 0.02
        pitch = 0.0 if last is None else last.pitch_rad
        thrust = 0.5 if last is None else last.thrust
        telemetry = VehicleTelemetry(
            t_s=t,
            position_m=(x, 0.0, 10.0),
            velocity_mps=(v, 0.0, 0.0),
            roll_rad=0.0,
            pitch_rad=pitch,
            yaw_rad=0.0,
        )
        moved = dataclasses.replace(rover, t_s=t, position_m=(2.0 + 20.0 * t, 0.0, 0.4))
        flag = dataclasses.replace(flag, t_s=t)
        last = pipeline.step(CycleInputs(telemetry, flag, None, moved)).setpoint
        v += (thrust / 0.5 * GRAVITY_MPS2 * math.sin(pitch) - 0.25 * v) * 0.02
        x += v * 0.02
    assert last is not None and math.degrees(last.pitch_rad) > 20.0
    pipeline.automaton._switch(
        telemetry.t_s, FlightMode.LANDED, "touchdown: the descent stopped on the pad"
    )
    ramp = [
        pipeline.step(
            CycleInputs(
                dataclasses.replace(telemetry, t_s=telemetry.t_s + k * 0.2), flag, None, moved
            )
        ).setpoint
        for k in range(1, 6)
    ]
    assert all(s is not None and s.pitch_rad == pytest.approx(last.pitch_rad) for s in ramp)
    thrusts = [s.thrust for s in ramp]
    assert thrusts == sorted(thrusts, reverse=True) and thrusts[-1] < 0.3 * last.thrust
