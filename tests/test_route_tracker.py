"""A field rover's route: configured as waypoints, located from noisy positions, windowed.

The staircase written out as waypoints must be the staircase (the emulator's own
closed-form path, an independent construction), so the window a daemon computes
from ``[route]`` is the one fast mode computes from the scenario's path.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from emulator.hil_configs import route_table
from emulator.realism import FIELD
from emulator.realism.rover_broadcast import RoverBroadcast
from emulator.rover_motion import RoverMotion, staircase_path
from emulator.scenario_loader import load_scenario
from rover_link.config_table import ConfigError
from rover_link.daemon import route_tracker
from rover_link.daemon_config import parse_config, route_path
from rover_link.landing_window import StraightBounds, landing_window
from rover_link.messages import RoverState
from rover_link.route_geometry import open_waypoint_path
from rover_link.route_tracker import RouteTracker

REPO = Path(__file__).resolve().parents[1]
STAIRS = [(0.0, 0.0)] + [
    p for k in range(1, 6) for p in ((30.0 * k, 10.0 * (k - 1)), (30.0 * k, 10.0 * k))
]


def test_the_staircase_as_waypoints_is_the_staircase():
    as_waypoints = open_waypoint_path(tuple(STAIRS), 5.0)
    closed_form = staircase_path(30.0, 10.0, 0.0, 5.0)
    for s in np.linspace(0.0, 160.0, 641):  # the written-out steps end at 175 m
        a, b = as_waypoints.sample(float(s)), closed_form.sample(float(s))
        assert math.hypot(a.x_m - b.x_m, a.y_m - b.y_m) < 1e-9
        assert a.curvature_1pm == pytest.approx(b.curvature_1pm, abs=1e-12)


def _state(x, y, speed=5.0, heading=0.0):
    v = (speed * math.cos(heading), speed * math.sin(heading), 0.0)
    return RoverState(0.0, (x, y, 0.4), v, (0.0, 0.0, 0.0), heading, 0.0)


def test_the_tracker_follows_a_noisy_rover_along_its_route():
    path = open_waypoint_path(tuple(STAIRS), 5.0)
    tracker = RouteTracker(path, StraightBounds())
    rng = np.random.default_rng(3)
    errors = []
    for s in np.arange(0.0, 150.0, 0.5):  # 10 Hz at 5 m/s
        p = path.sample(float(s))
        noise = rng.normal(0.0, 0.5, 2)
        state = _state(p.x_m + noise[0], p.y_m + noise[1], heading=p.heading_rad)
        window = tracker.window(state)
        assert window is not None and tracker.s_m is not None
        errors.append(abs(tracker.s_m - s))
    # 0.5 m GNSS noise: along a leg it is the noise's along-track part; in a 5 m corner a
    # sideways error reads as an arc length error too (at most about 2 m, 0.4 s at 5 m/s).
    assert np.percentile(errors, 90) < 1.0 and max(errors) < 3.0
    exact = landing_window(path.curvature, 5.0, 5.0, StraightBounds())
    fresh = RouteTracker(path, StraightBounds())
    assert fresh.window(_state(5.0, 0.0)) == exact


def test_off_its_route_the_window_is_unknown_and_found_again_on_it():
    tracker = RouteTracker(open_waypoint_path(tuple(STAIRS), 5.0), StraightBounds())
    assert tracker.window(_state(10.0, 0.3)) is not None
    assert tracker.window(_state(10.0, 40.0)) is None and tracker.s_m is None
    assert tracker.window(_state(45.0, 10.2)) is not None
    # 25 m to the first corner, two 5 m quarter arcs, 10 m of the second leg.
    assert tracker.s_m == pytest.approx(25.0 + 2 * 0.5 * math.pi * 5.0 + 10.0, abs=0.3)


def _daemon(extra: str, policy: str = "route"):
    text = f"""
[rover]
source = "udp-state"
bind = "127.0.0.1:0"
public_key_hex = "3ccd241cffc9b3618044b97d036d8614593d8b017c340f1dee8773385517654b"
[landing]
policy = "{policy}"
[queue]
uav_ids = [1]
landing_timeout_s = 60
[link]
transport = "udp"
bind = "127.0.0.1:0"
peers = ["127.0.0.1:47801"]
key_hex = "{"11" * 32}"
uav_keys_hex = {{ "1" = "{"22" * 32}" }}
{extra}
"""
    import tomllib

    return parse_config(tomllib.loads(text), "rover.toml", REPO)


def test_the_daemon_reads_its_route_and_tracks_it_only_for_the_route_policy():
    route = "[route]\npoints = [[0, 0], [30, 0], [30, 10], [60, 10]]\ncorner_radius_m = 5\n"
    config = _daemon(route)
    assert config.route is not None and config.route.points[1] == (30.0, 0.0)
    assert route_path(config.route).curvature(27.0) == pytest.approx(0.2)
    tracker = route_tracker(config)
    assert tracker is not None and tracker.window(_state(10.0, 0.0)) is not None
    assert route_tracker(_daemon(route, policy="straight-only")) is None
    assert _daemon("").route is None and route_tracker(_daemon("")) is None


@pytest.mark.parametrize(
    "route",
    [
        "points = [[0, 0]]",
        "points = [[0, 0], [1, 0], [0, 0]]",  # straight back on itself
        'points = [[0, 0], ["a", 1]]',
        "points = [[0, 0], [10, 0]]\ncorner_radius_m = 0",
        "points = [[0, 0], [10, 0]]\nspeed = 3",
    ],
)
def test_a_route_that_cannot_be_driven_is_refused_naming_its_key(route):
    with pytest.raises(ConfigError) as refused:
        _daemon(f"[route]\n{route}\n")
    assert "'route." in str(refused.value)


def test_hil_writes_the_staircase_as_the_route_in_the_rovers_own_frame():
    scenario = load_scenario(REPO / "scenarios/field-staircase-5mps-route.toml")
    scenario = dataclasses.replace(scenario, realism=FIELD)
    broadcast = RoverBroadcast(scenario.realism, scenario.seed)
    table = route_table(scenario, broadcast)
    assert table is not None and table["corner_radius_m"] == 5.0
    path = open_waypoint_path(tuple(tuple(p) for p in table["points"]), 5.0)
    motion = RoverMotion(scenario.rover)
    for t in (0.0, 13.0, 77.0, 119.0):
        truth = motion.state_at(t)
        x, y = broadcast.to_rover_frame(
            truth.position_m[0] - broadcast.origin_m[0], truth.position_m[1] - broadcast.origin_m[1]
        )
        p = path.sample(motion.distance_at(t))
        assert math.hypot(p.x_m - x, p.y_m - y) < 1e-6
    always = dataclasses.replace(
        scenario, landing=dataclasses.replace(scenario.landing, policy="always")
    )
    assert route_table(always, broadcast) is None
