"""The automaton with a landing window: wait through a corner, go around, commit, give up.

Each case is also flown without a window, where the automaton must do exactly what it
did before (the old rover, no route).
"""

import math

import pytest

from companion.landing.automaton import AutomatonConfig, LandingAutomaton, descent_time_s
from companion.messages import FlightMode, LandingFlag, TargetEstimate, VehicleTelemetry
from companion.safety.fault_table import Condition
from rover_link.messages import LandingWindow

CFG = AutomatonConfig()


def _telemetry(t, vz=-0.5):
    return VehicleTelemetry(t, (0, 0, 5), (0, 0, vz), 0, 0, 0)


def _estimate(t, height):
    return TargetEstimate(t, "truth", (0.0, 0, -height), (0, 0, 0), (0, 0, 0), 0, 0)


def _flag(t, window, safe=True):
    return LandingFlag(t, safe, 1, (1,), window=window)


def test_descent_time_integrates_the_vertical_reference_law():
    # dh/dt = -(0.35 + 0.35 h): from 1 m, ln 2 / 0.35 s; stepped numerically as a check;
    # then the spool-down on the pad.
    assert descent_time_s(1.0, CFG) == pytest.approx(math.log(2.0) / 0.35 + CFG.window_on_pad_s)
    h, t, dt = 2.0, 0.0, 1e-4
    while h > 0.0:
        h -= (0.35 + 0.35 * h) * dt
        t += dt
    assert descent_time_s(2.0, CFG) - CFG.window_on_pad_s == pytest.approx(t, abs=1e-3)


def test_low_it_waits_for_a_window_that_covers_the_descent_plus_the_margin():
    a = LandingAutomaton(1, CFG)
    need = descent_time_s(1.0, CFG) + CFG.window_start_margin_s  # 3.48 s from 1 m
    short = LandingWindow(need - 0.1, 3.0, 4.0)
    assert a.update(_telemetry(0), _flag(0, short), _estimate(0, 1.0)) is None
    assert a.mode is FlightMode.HOVER_TRACK and "waiting close" in a.window_note
    switched = a.update(_telemetry(1), _flag(1, LandingWindow(need, 8.0, 4.0)), _estimate(1, 1.0))
    assert switched is not None and switched.to_mode is FlightMode.LAND


def test_without_a_window_the_same_uav_descends_at_once():
    a = LandingAutomaton(1, CFG)
    switched = a.update(_telemetry(0), _flag(0, None), _estimate(0, 1.0))
    assert switched is not None and switched.to_mode is FlightMode.LAND


def test_high_above_the_floor_any_safe_stretch_carries_it_part_of_the_way():
    a = LandingAutomaton(1, CFG)
    switched = a.update(_telemetry(0), _flag(0, LandingWindow(1.6, 5.0, 4.0)), _estimate(0, 8.0))
    assert switched is not None and switched.to_mode is FlightMode.LAND
    # Still high when the window closes: it keeps descending toward the floor.
    assert (
        a.update(_telemetry(1), _flag(1, LandingWindow(0.5, 3.5, 4.0)), _estimate(1, 3.0)) is None
    )


def test_a_window_closing_low_in_the_descent_goes_around_above_the_commit_height():
    a = LandingAutomaton(1, CFG)
    a.update(_telemetry(0), _flag(0, LandingWindow(4.0, 7.0, 4.0)), _estimate(0, 1.2))
    assert a.mode is FlightMode.LAND
    # 0.9 m needs 1.8 s down and 1 s on the pad: 3.0 s left is enough to go on, 2.0 s is not.
    assert (
        a.update(_telemetry(1), _flag(1, LandingWindow(3.0, 6.0, 4.0)), _estimate(1, 0.9)) is None
    )
    back = a.update(_telemetry(2), _flag(2, LandingWindow(2.0, 5.0, 4.0)), _estimate(2, 0.9))
    assert back is not None and back.to_mode is FlightMode.HOVER_TRACK
    assert back.reason == "abort: the straight road ends before the descent"
    assert a.window_go_arounds == 1 and "went around 1 time" in a.window_note


def test_below_the_commit_height_a_closing_window_is_finished():
    a = LandingAutomaton(1, CFG)
    a.update(_telemetry(0), _flag(0, LandingWindow(4.0, 7.0, 4.0)), _estimate(0, 1.2))
    closed = _flag(1, LandingWindow(0.0, 2.0, 4.0))
    assert a.update(_telemetry(1), closed, _estimate(1, 0.4)) is None
    assert a.mode is FlightMode.LAND


def test_a_route_without_a_stretch_for_the_last_metre_aborts_saying_so():
    a = LandingAutomaton(1, CFG)
    too_short = LandingWindow(0.0, 1.0, 2.5)  # 8 m/s on the staircase: 20 m legs
    assert descent_time_s(CFG.window_hold_height_m, CFG) + CFG.window_start_margin_s > 2.5
    t = 0.0
    while t < CFG.no_window_abort_s - 0.1:
        assert a.update(_telemetry(t), _flag(t, too_short, safe=False), _estimate(t, 1.0)) is None
        t += 0.1
    t = CFG.no_window_abort_s
    aborted = a.update(_telemetry(t), _flag(t, too_short, safe=False), _estimate(t, 1.0))
    assert aborted is not None and aborted.to_mode is FlightMode.ABORTED
    assert a.abort_condition is Condition.NO_LANDING_WINDOW
    assert "2.5 s" in a.abort_reason and "no landing window" in a.abort_reason


def test_one_long_enough_stretch_restarts_the_no_window_timer():
    a = LandingAutomaton(1, CFG)
    short, usable = LandingWindow(0.0, 1.0, 2.5), LandingWindow(0.0, 1.0, 4.0)  # 8, 5 m/s
    for k in range(300):
        t = k * 0.1
        window = usable if k == 150 else short
        a.update(_telemetry(t), _flag(t, window, safe=False), _estimate(t, 1.0))
    assert a.mode is FlightMode.HOVER_TRACK  # 15 s short, one usable, 15 s short again


def test_an_unknown_window_never_starts_the_no_window_timer():
    a = LandingAutomaton(1, AutomatonConfig(rover_unsafe_abort_s=1000.0))
    for k in range(400):
        t = k * 0.1
        a.update(_telemetry(t), _flag(t, None, safe=False), _estimate(t, 1.0))
    assert a.mode is FlightMode.HOVER_TRACK and a.window_note == ""


def test_after_a_go_around_it_climbs_for_a_while_before_starting_again():
    a = LandingAutomaton(1, CFG)
    wide = LandingWindow(10.0, 13.0, 4.0)
    a.update(_telemetry(0), _flag(0, wide), _estimate(0, 1.2))
    back = a.update(_telemetry(1), _flag(1, LandingWindow(1.0, 4.0, 4.0)), _estimate(1, 0.8))
    assert back is not None and back.to_mode is FlightMode.HOVER_TRACK
    # A wide window again at once: not within window_go_around_s of the go-around ...
    assert a.update(_telemetry(1.5), _flag(1.5, wide), _estimate(1.5, 0.8)) is None
    assert "climbing back" in a.window_note
    # ... but after it.
    again = a.update(_telemetry(2.1), _flag(2.1, wide), _estimate(2.1, 0.95))
    assert again is not None and again.to_mode is FlightMode.LAND
