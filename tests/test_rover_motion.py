"""The rover's ground-truth motion is self-consistent and matches its path's geometry.

Derivatives are checked against central differences of the state itself, and
geometry against independent constructions (brute-force polylines, explicit
waypoint lists, closed-form lap lengths).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from emulator.rover_motion import (
    RepeatingChain,
    RoverMotion,
    SineCurve,
    SpeedProfile,
    build_path,
)
from emulator.scenario import (
    PathSpec,
    RoverSpec,
    SinePath,
    StaircasePath,
    StraightPath,
    WaypointPath,
)

SQUARE = ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0))
PROFILE = ((0.0, 0.0), (3.0, 3.0), (6.0, 3.0), (9.0, 0.5), (12.0, 2.0))

PATHS: dict[str, PathSpec] = {
    "straight": StraightPath(heading_deg=30.0),
    "waypoints": WaypointPath(
        points=((0.0, 0.0), (10.0, 0.0), (14.0, 6.0), (5.0, 9.0)), corner_radius_m=2.0
    ),
    "waypoints_loop": WaypointPath(points=SQUARE, loop=True, corner_radius_m=1.5),
    "sine": SinePath(amplitude_m=5.0, wavelength_m=20.0, heading_deg=20.0),
    "staircase": StaircasePath(step_length_m=5.0, step_width_m=3.0, corner_radius_m=1.0),
    "staircase_right": StaircasePath(
        step_length_m=4.0, step_width_m=-2.5, heading_deg=-45.0, corner_radius_m=0.8
    ),
}

SPEEDS = {
    "constant": {"speed_mps": 2.0},
    "profile": {"speed_mps": None, "speed_profile": PROFILE},
}

H_S = 1e-4
TIMES = np.linspace(0.05, 30.0, 397)


def motion(path_name: str, speed_name: str) -> RoverMotion:
    return RoverMotion(RoverSpec(path=PATHS[path_name], **SPEEDS[speed_name]))


def profile_speed(t_s: float) -> float:
    ts, vs = zip(*PROFILE, strict=True)
    return float(np.interp(t_s, ts, vs))


def vec(values: tuple[float, ...]) -> np.ndarray:
    return np.array(values, dtype=float)


def smooth_around(m: RoverMotion, t_s: float) -> bool:
    """No curvature or speed-slope jump within ±H_S of ``t_s`` (where derivatives exist)."""
    kinks = [
        m.speed.at(t_s - H_S).accel_mps2 - m.speed.at(t_s + H_S).accel_mps2,
        m.path.curvature(m.distance_at(t_s - H_S)) - m.path.curvature(m.distance_at(t_s + H_S)),
    ]
    return all(abs(k) < 1e-3 for k in kinks)


ALL_CASES = [(p, s) for p in PATHS for s in SPEEDS]


@pytest.mark.parametrize(("path_name", "speed_name"), ALL_CASES)
def test_velocity_is_derivative_of_position(path_name: str, speed_name: str) -> None:
    m = motion(path_name, speed_name)
    checked = 0
    for t in TIMES:
        if not smooth_around(m, t):
            continue  # a curvature jump inside the stencil spoils the O(h²) difference
        checked += 1
        numeric = (vec(m.state_at(t + H_S).position_m) - vec(m.state_at(t - H_S).position_m)) / (
            2 * H_S
        )
        assert np.allclose(numeric, m.state_at(t).velocity_mps, rtol=0, atol=1e-6), t
    assert checked > 0.8 * len(TIMES)


@pytest.mark.parametrize(("path_name", "speed_name"), ALL_CASES)
def test_acceleration_and_yaw_rate_are_derivatives(path_name: str, speed_name: str) -> None:
    m = motion(path_name, speed_name)
    checked = 0
    for t in TIMES:
        if not smooth_around(m, t):
            continue
        lo, mid, hi = m.state_at(t - H_S), m.state_at(t), m.state_at(t + H_S)
        d_velocity = (vec(hi.velocity_mps) - vec(lo.velocity_mps)) / (2 * H_S)
        d_heading = (hi.heading_rad - lo.heading_rad) / (2 * H_S)
        assert np.allclose(d_velocity, mid.acceleration_mps2, rtol=0, atol=1e-6), t
        assert d_heading == pytest.approx(mid.yaw_rate_radps, abs=1e-6), t
        checked += 1
    assert checked > 0.8 * len(TIMES)


@pytest.mark.parametrize(("path_name", "speed_name"), ALL_CASES)
def test_speed_and_heading_match_the_velocity(path_name: str, speed_name: str) -> None:
    m = motion(path_name, speed_name)
    for t in TIMES:
        state = m.state_at(t)
        expected = 2.0 if speed_name == "constant" else profile_speed(t)
        vx, vy, vz = state.velocity_mps
        assert math.hypot(vx, vy) == pytest.approx(expected, abs=1e-12)
        assert vz == 0.0
        assert state.acceleration_mps2[2] == 0.0
        assert state.position_m[2] == 0.4
        if expected > 1e-9:
            diff = math.remainder(state.heading_rad - math.atan2(vy, vx), 2 * math.pi)
            assert abs(diff) < 1e-12


@pytest.mark.parametrize("path_name", list(PATHS))
def test_heading_is_continuous_and_unwrapped(path_name: str) -> None:
    path = build_path(PATHS[path_name])
    s = np.linspace(0.0, 200.0, 20001)
    headings = np.array([path.heading(x) for x in s])
    points = np.array([path.point(x) for x in s])
    assert np.max(np.abs(np.diff(headings))) < 0.05
    steps = np.hypot(*np.diff(points, axis=0).T)
    assert np.all(steps <= (s[1] - s[0]) * (1 + 1e-9))
    assert np.all(steps >= (s[1] - s[0]) * 0.9)


def test_distance_is_exact_integral_of_the_speed_profile() -> None:
    m = motion("straight", "profile")
    ts, vs = zip(*PROFILE, strict=True)
    for t in (0.0, 1.3, 3.0, 4.7, 7.2, 9.0, 11.1, 20.0):
        reference, _ = integrate.quad(lambda x: np.interp(x, ts, vs), 0.0, t, points=ts, limit=200)
        assert m.distance_at(t) == pytest.approx(reference, abs=1e-10)


def test_profile_is_held_before_first_and_after_last_point() -> None:
    profile = SpeedProfile(((2.0, 1.0), (4.0, 3.0)))
    assert profile.at(1.0) == (1.0, 1.0, 0.0)
    assert profile.at(3.0) == pytest.approx((2.0 + 1.5, 2.0, 1.0))
    assert profile.at(10.0) == pytest.approx((2.0 + 4.0 + 18.0, 3.0, 0.0))


@pytest.mark.parametrize("path_name", list(PATHS))
def test_zero_speed_is_a_stationary_rover(path_name: str) -> None:
    m = RoverMotion(RoverSpec(path=PATHS[path_name], speed_mps=0.0))
    first = m.state_at(0.0)
    for t in (0.0, 1.0, 100.0):
        state = m.state_at(t)
        assert state.position_m == first.position_m
        assert state.velocity_mps == (0.0, 0.0, 0.0)
        assert state.acceleration_mps2 == (0.0, 0.0, 0.0)
        assert state.yaw_rate_radps == 0.0


def test_straight_path_starts_at_origin_along_its_heading() -> None:
    path = build_path(StraightPath(heading_deg=120.0))
    x, y = path.point(10.0)
    assert (x, y) == pytest.approx(
        (10 * math.cos(math.radians(120)), 10 * math.sin(math.radians(120)))
    )
    assert path.point(0.0) == (0.0, 0.0)
    assert path.curvature(5.0) == 0.0


def test_waypoint_corner_arcs_have_the_corner_radius() -> None:
    path = build_path(
        WaypointPath(points=((0.0, 0.0), (10.0, 0.0), (10.0, 10.0)), corner_radius_m=2.0)
    )
    assert path.point(0.0) == (0.0, 0.0)
    arc_start, arc_length = 8.0, math.pi  # tangent length 2, quarter circle of radius 2
    assert path.curvature(arc_start + 0.5 * arc_length) == pytest.approx(0.5)
    assert path.curvature(arc_start - 1e-6) == 0.0
    assert path.curvature(arc_start + arc_length + 1e-6) == 0.0
    centre = np.array([8.0, 2.0])
    for s in np.linspace(arc_start, arc_start + arc_length, 7):
        assert np.linalg.norm(vec(path.point(s)) - centre) == pytest.approx(2.0, abs=1e-12)
    assert path.point(arc_start + arc_length) == pytest.approx((10.0, 2.0), abs=1e-12)
    assert path.heading(arc_start + arc_length) == pytest.approx(math.pi / 2)


def test_right_turn_has_negative_curvature() -> None:
    path = build_path(
        WaypointPath(points=((0.0, 0.0), (10.0, 0.0), (10.0, -10.0)), corner_radius_m=1.0)
    )
    assert path.curvature(9.0 + math.pi / 4) == pytest.approx(-1.0)
    assert path.heading(100.0) == pytest.approx(-math.pi / 2)


def test_corner_radius_is_clipped_to_half_the_shorter_leg() -> None:
    path = build_path(
        WaypointPath(points=((0.0, 0.0), (2.0, 0.0), (2.0, 10.0)), corner_radius_m=5.0)
    )
    # Half of the 2 m leg is 1 m of tangent: a 90° corner gets radius 1.
    assert path.curvature(1.0 + math.pi / 4) == pytest.approx(1.0)
    assert path.point(1.0 + math.pi / 2) == pytest.approx((2.0, 1.0), abs=1e-12)


def test_open_waypoint_path_goes_on_straight_past_the_last_point() -> None:
    spec = PATHS["waypoints"]
    assert isinstance(spec, WaypointPath)
    path = build_path(spec)
    (x0, y0), (x1, y1) = spec.points[-2], spec.points[-1]
    direction = np.array([x1 - x0, y1 - y0]) / math.hypot(x1 - x0, y1 - y0)
    far = 1e4
    p, q = vec(path.point(far)), vec(path.point(far + 50.0))
    assert q - p == pytest.approx(50.0 * direction, abs=1e-9)
    # ...on the line through the last leg.
    offset = p - np.array([x1, y1])
    assert abs(offset[0] * direction[1] - offset[1] * direction[0]) < 1e-9
    assert path.curvature(far) == 0.0


def test_loop_returns_to_the_same_point_after_one_lap() -> None:
    radius = 1.5
    path = build_path(WaypointPath(points=SQUARE, loop=True, corner_radius_m=radius))
    assert isinstance(path, RepeatingChain)
    lap = 40.0 - 8 * radius + 2 * math.pi * radius
    assert path.lap_length_m == pytest.approx(lap, abs=1e-12)
    assert path.point(0.0) == pytest.approx((radius, 0.0), abs=1e-12)
    assert path.heading(0.0) == 0.0
    for s in (0.0, 3.3, 9.5, 17.0, 30.0):
        for laps in (1, 7, 300):
            assert path.point(s + laps * lap) == pytest.approx(path.point(s), abs=1e-9)
            assert path.heading(s + laps * lap) == pytest.approx(
                path.heading(s) + laps * 2 * math.pi, abs=1e-9
            )
    assert path.curvature(10.0 - 2 * radius + 0.5 * math.pi * radius / 2) == pytest.approx(
        1 / radius
    )


def test_clockwise_loop_heading_decreases_per_lap() -> None:
    path = build_path(WaypointPath(points=SQUARE[::-1], loop=True, corner_radius_m=1.0))
    assert isinstance(path, RepeatingChain)
    assert path.heading(path.lap_length_m) == pytest.approx(path.heading(0.0) - 2 * math.pi)


def test_loop_closing_point_repeated_is_the_same_loop() -> None:
    closed = build_path(WaypointPath(points=(*SQUARE, SQUARE[0]), loop=True, corner_radius_m=1.0))
    plain = build_path(WaypointPath(points=SQUARE, loop=True, corner_radius_m=1.0))
    for s in (0.0, 12.3, 99.0):
        assert closed.point(s) == plain.point(s)


def staircase_waypoints(length: float, width: float, steps: int) -> tuple[tuple[float, float], ...]:
    points = [(0.0, 0.0)]
    for i in range(steps):
        points.append(((i + 1) * length, i * width))
        points.append(((i + 1) * length, (i + 1) * width))
    return tuple(points)


def test_staircase_far_away_is_still_exactly_on_its_leg() -> None:
    length, width, radius = 5.0, 3.0, 1.0
    path = build_path(
        StaircasePath(step_length_m=length, step_width_m=width, corner_radius_m=radius)
    )
    assert isinstance(path, RepeatingChain)
    lap = length + width - 4 * radius + math.pi * radius
    assert path.lap_length_m == pytest.approx(lap, abs=1e-12)
    # Middle of the straight part of step 1000's horizontal leg.
    s = radius + 1000 * lap + 0.5 * (length - 2 * radius)
    assert path.point(s) == pytest.approx((1000.5 * length, 1000 * width), abs=1e-9)
    assert path.heading(s) == pytest.approx(0.0, abs=1e-12)
    # Middle of a vertical leg.
    s = radius + 1500 * lap + (length - 2 * radius) + 0.5 * math.pi * radius + 0.5
    assert path.point(s) == pytest.approx((1501 * length, 1500 * width + 1.5), abs=1e-9)
    assert path.heading(s) == pytest.approx(math.pi / 2, abs=1e-12)


def test_staircase_matches_the_same_steps_as_explicit_waypoints() -> None:
    length, width, radius = 5.0, -3.0, 1.0
    stairs = build_path(
        StaircasePath(step_length_m=length, step_width_m=width, corner_radius_m=radius)
    )
    listed = build_path(
        WaypointPath(points=staircase_waypoints(length, width, 2000), corner_radius_m=radius)
    )
    for s in (0.0, 0.5, 4.2, 5.3, 77.7, 1e3, 1e4):
        assert stairs.point(s) == pytest.approx(listed.point(s), abs=1e-8)
        assert stairs.heading(s) == pytest.approx(listed.heading(s), abs=1e-9)
        assert stairs.curvature(s) == pytest.approx(listed.curvature(s), abs=1e-9)


def test_staircase_corners_are_clipped_to_half_a_step() -> None:
    path = build_path(StaircasePath(step_length_m=5.0, step_width_m=1.0, corner_radius_m=2.0))
    curvatures = {round(abs(path.curvature(s)), 9) for s in np.linspace(0.0, 50.0, 5001)}
    assert curvatures == {0.0, 2.0}


def test_sine_point_lies_on_the_sine() -> None:
    amplitude, wavelength = 5.0, 20.0
    path = build_path(SinePath(amplitude_m=amplitude, wavelength_m=wavelength))
    for s in np.linspace(0.0, 500.0, 101):
        x, y = path.point(s)
        assert y == pytest.approx(amplitude * math.sin(2 * math.pi * x / wavelength), abs=1e-12)


def test_turned_sine_lies_on_the_sine_in_its_frame() -> None:
    heading = math.radians(20.0)
    path = build_path(PATHS["sine"])
    for s in np.linspace(0.0, 300.0, 61):
        x, y = path.point(s)
        xf = x * math.cos(heading) + y * math.sin(heading)
        yf = -x * math.sin(heading) + y * math.cos(heading)
        assert yf == pytest.approx(5.0 * math.sin(2 * math.pi * xf / 20.0), abs=1e-11)


@pytest.mark.parametrize("amplitude", [0.3, 5.0, 40.0])
def test_sine_arc_length_matches_a_brute_force_polyline(amplitude: float) -> None:
    wavelength = 20.0
    path = build_path(SinePath(amplitude_m=amplitude, wavelength_m=wavelength))
    assert isinstance(path, SineCurve)
    for s in (7.0, 123.4, 1000.0):
        x_end = path.point(s)[0]
        x = np.linspace(0.0, x_end, 2_000_001)
        y = amplitude * np.sin(2 * np.pi * x / wavelength)
        polyline = float(np.sum(np.hypot(np.diff(x), np.diff(y))))
        assert polyline == pytest.approx(s, rel=1e-9)


def test_sine_inverse_arc_length_is_newton_exact() -> None:
    path = build_path(SinePath(amplitude_m=5.0, wavelength_m=20.0))
    assert isinstance(path, SineCurve)
    k, c = 2 * math.pi / 20.0, 5.0 * 2 * math.pi / 20.0
    for s in (0.1, 3.0, 17.5, 49.9):
        x = path.x_at(s)
        arc, _ = integrate.quad(
            lambda u: math.hypot(1.0, c * math.cos(k * u)), 0.0, x, epsabs=1e-14
        )
        assert arc == pytest.approx(s, abs=1e-12)


def test_sine_curvature_matches_the_closed_form() -> None:
    amplitude, wavelength = 5.0, 20.0
    path = build_path(SinePath(amplitude_m=amplitude, wavelength_m=wavelength))
    k = 2 * math.pi / wavelength
    for s in np.linspace(0.0, 100.0, 41):
        x, _ = path.point(s)
        dy = amplitude * k * math.cos(k * x)
        ddy = -amplitude * k * k * math.sin(k * x)
        assert path.curvature(s) == pytest.approx(ddy / (1 + dy * dy) ** 1.5, abs=1e-12)


def test_flat_sine_is_a_straight_line() -> None:
    path = build_path(SinePath(amplitude_m=0.0, heading_deg=90.0))
    assert path.point(3.0) == pytest.approx((0.0, 3.0))
    assert path.curvature(3.0) == 0.0


@pytest.mark.parametrize(
    "spec",
    [
        WaypointPath(points=SQUARE, corner_radius_m=0.0),
        StaircasePath(step_length_m=5.0, step_width_m=3.0, corner_radius_m=0.0),
        WaypointPath(points=((0.0, 0.0), (10.0, 0.0), (5.0, 0.0))),
        WaypointPath(points=((0.0, 0.0), (0.0, 0.0))),
        WaypointPath(points=((0.0, 0.0), (10.0, 0.0)), loop=True),
        SinePath(amplitude_m=1.0, wavelength_m=0.0),
    ],
)
def test_impossible_paths_are_refused(spec: PathSpec) -> None:
    with pytest.raises(ValueError):
        build_path(spec)


def test_bad_speeds_and_times_are_refused() -> None:
    with pytest.raises(ValueError):
        RoverMotion(RoverSpec(path=StraightPath(), speed_mps=-1.0))
    with pytest.raises(ValueError):
        RoverMotion(RoverSpec(path=StraightPath(), speed_profile=((0.0, 1.0), (0.0, 2.0))))
    m = RoverMotion(RoverSpec(path=StraightPath()))
    with pytest.raises(ValueError):
        m.state_at(-0.1)
