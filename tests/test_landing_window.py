"""The landing window from the rover's route, and the "route" policy that says safe from it.

The window is checked against the staircase's closed-form geometry: its legs and
5 m arcs have known lengths, so the seconds of straight road are known exactly
(to the walk's 0.5 m step).
"""

import math

import pytest

from emulator.rover_motion import SineCurve, staircase_path, straight_path
from rover_link.coordinator import RoverCoordinator
from rover_link.landing_policy import LandingSafetyPolicy, SafetyThresholds
from rover_link.landing_window import StraightBounds, is_straight, landing_window
from rover_link.messages import LandingWindow, RoverState

BOUNDS = StraightBounds()
STEP_S = BOUNDS.step_m  # one walk step, in seconds at 1 m/s


def test_a_straight_road_is_straight_to_the_horizon():
    path = straight_path(0.3)
    w = landing_window(path.curvature, 123.0, 8.0, BOUNDS)
    assert w.straight_left_s == pytest.approx(BOUNDS.horizon_s)
    assert w.next_straight_s == 0.0


def test_a_rover_standing_still_has_the_whole_horizon():
    path = staircase_path(30, 10, 0.0, 5)
    w = landing_window(path.curvature, 27.0, 0.0, BOUNDS)  # in the corner, but stopped
    assert w == LandingWindow(BOUNDS.horizon_s, BOUNDS.horizon_s, BOUNDS.horizon_s)


@pytest.mark.parametrize("speed", [4.0, 5.0, 8.0])
def test_the_staircase_corners_split_the_road_into_its_straight_legs(speed):
    """Lead-in 5 m, then per lap: 20 m straight, two 5 m quarter arcs (no leg between them
    on a 10 m step), 20 m straight. From s = 5 m the first leg is all ahead."""
    path = staircase_path(30, 10, 0.0, 5)
    arcs_m = 2 * (0.5 * math.pi * 5)
    tol = BOUNDS.step_m / speed
    w = landing_window(path.curvature, 5.0, speed, BOUNDS)
    assert w.straight_left_s == pytest.approx(20.0 / speed, abs=tol)
    assert w.next_straight_in_s == pytest.approx((20.0 + arcs_m) / speed, abs=tol)
    assert w.next_straight_s == pytest.approx(20.0 / speed, abs=tol)
    # In the corner: no straight road now; the next leg begins where the arcs end.
    in_corner = landing_window(path.curvature, 25.0 + 3.0, speed, BOUNDS)
    assert in_corner.straight_left_s == 0.0
    assert in_corner.next_straight_in_s == pytest.approx((arcs_m - 3.0) / speed, abs=tol)
    assert in_corner.next_straight_s == pytest.approx(20.0 / speed, abs=tol)


def test_slowly_the_staircase_corners_count_as_straight():
    """At 2 m/s the 5 m corners turn at 23 deg/s and push 0.8 m/s²: within the bounds,
    as the policy "always" landed there every time."""
    path = staircase_path(30, 10, 0.0, 5)
    assert landing_window(path.curvature, 5.0, 2.0, BOUNDS).straight_left_s == BOUNDS.horizon_s
    assert landing_window(path.curvature, 5.0, 3.0, BOUNDS).straight_left_s < 7.0


def test_the_sine_is_straight_where_its_curvature_allows_at_that_speed():
    sine = SineCurve(2.0, 40.0, 0.0)  # the field campaign's: up to 0.049 1/m
    assert landing_window(sine.curvature, 0.0, 8.0, BOUNDS).straight_left_s == BOUNDS.horizon_s
    paper = SineCurve(5.0, 20.0, 0.0)  # the paper's 8c: up to 0.49 1/m, 28 deg/s at 1 m/s
    assert 0.0 < landing_window(paper.curvature, 0.0, 1.0, BOUNDS).straight_left_s < 10.0
    sharp = StraightBounds(max_lateral_mps2=0.5, max_yaw_rate_dps=90.0)
    w = landing_window(sine.curvature, 0.0, 4.0, sharp)
    # y = 2 sin(2πx/40) is straightest at its zero crossings (s = 0) and bends hardest at
    # its peaks: the window there ends before the first peak and the next one comes back.
    assert 0.0 < w.straight_left_s < sine.wavelength_arc_m / 4 / 4.0
    assert w.next_straight_in_s > w.straight_left_s and w.next_straight_s > 0.0
    for k in range(40):
        s = k * 0.25
        expected = is_straight(sine.curvature(s), 4.0, sharp)
        assert (landing_window(sine.curvature, s, 4.0, sharp).straight_left_s > 0.0) == expected


def test_bounds_refuse_nonsense():
    with pytest.raises(ValueError):
        StraightBounds(horizon_s=1000.0)
    with pytest.raises(ValueError):
        StraightBounds(max_lateral_mps2=0.0)


def _state(t, yaw_rate=0.0):
    return RoverState(t, (0.0, 0.0, 0.4), (5.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, yaw_rate)


def test_route_policy_is_safe_while_the_window_lasts_min_window_s():
    policy = LandingSafetyPolicy(SafetyThresholds(policy="route", min_window_s=1.5))
    assert policy.update(_state(0.0), LandingWindow(4.0, 7.0, 4.0))
    assert policy.update(_state(0.1), LandingWindow(1.5, 4.5, 4.0))
    assert not policy.update(_state(0.2), LandingWindow(1.4, 4.4, 4.0))  # ahead of a corner
    assert not policy.update(_state(0.3, yaw_rate=1.0), LandingWindow(0.0, 1.0, 4.0))
    # Straight again: safe at once, the window says how long the road stays straight.
    assert policy.update(_state(1.3), LandingWindow(4.0, 7.0, 4.0))


def test_route_policy_without_a_route_is_straight_only():
    thresholds = SafetyThresholds(policy="route", settle_s=1.0)
    route, straight = (
        LandingSafetyPolicy(thresholds),
        LandingSafetyPolicy(SafetyThresholds(policy="straight-only", settle_s=1.0)),
    )
    for t, yaw in [(0.0, 0.0), (1.0, 0.0), (1.1, 0.5), (1.5, 0.0), (2.6, 0.0)]:
        assert route.update(_state(t, yaw)) == straight.update(_state(t, yaw))


def test_the_coordinator_sends_the_window_counted_down_to_the_flag_time():
    c = RoverCoordinator(SafetyThresholds(policy="route"), [1], landing_timeout_s=60.0)
    c.on_rover_state(_state(0.0), 10.0, LandingWindow(3.0, 6.0, 4.0))
    flag = c.tick(10.2)
    assert flag.safe
    assert flag.window is not None
    assert flag.window.straight_left_s == pytest.approx(2.8)
    assert flag.window.next_straight_in_s == pytest.approx(5.8)
    assert flag.window.next_straight_s == 4.0
    assert c.tick(11.0).window is None  # the rover's state is stale: nothing promised
    c.on_rover_state(_state(1.0), 11.0)  # no route: no window
    assert c.tick(11.0).window is None
