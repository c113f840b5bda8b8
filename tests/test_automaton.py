"""The per-UAV automaton of Fig. 5a: land only when safe and cleared, abort when either drops."""

import numpy as np

from companion.landing.automaton import AutomatonConfig, LandingAutomaton
from companion.messages import FlightMode, LandingFlag, TargetEstimate, VehicleTelemetry
from companion.safety.fault_table import Condition


def _telemetry(t, landed=False):
    return VehicleTelemetry(t, (0, 0, 5), (0, 0, 0), 0, 0, 0, landed=landed)


def _estimate(t, height=5.0, valid=True):
    return TargetEstimate(t, "truth", (1, 0, -height), (0, 0, 0), (0, 0, 0), 0, 0, valid)


def _flag(t, safe=True, cleared=1):
    return LandingFlag(t, safe, cleared, (cleared,) if cleared else ())


def test_lands_only_when_safe_and_cleared():
    a = LandingAutomaton(1, AutomatonConfig())
    assert a.update(_telemetry(0), _flag(0, safe=False), _estimate(0)) is None
    assert a.update(_telemetry(1), _flag(1, cleared=2), _estimate(1)) is None
    assert a.update(_telemetry(2), None, _estimate(2)) is None
    assert a.update(_telemetry(3), _flag(3), _estimate(3, valid=False)) is None
    transition = a.update(_telemetry(4), _flag(4), _estimate(4))
    assert transition is not None and transition.to_mode is FlightMode.LAND
    assert a.mode is FlightMode.LAND


def test_flag_dropping_mid_descent_aborts_back_to_hover_track():
    a = LandingAutomaton(1, AutomatonConfig())
    a.update(_telemetry(0), _flag(0), _estimate(0))
    transition = a.update(_telemetry(1), _flag(1, safe=False), _estimate(1, height=3.0))
    assert transition is not None
    assert transition.to_mode is FlightMode.HOVER_TRACK and "unsafe" in transition.reason
    again = a.update(_telemetry(2), _flag(2), _estimate(2))
    assert again is not None and again.to_mode is FlightMode.LAND


def test_below_commit_height_the_descent_is_finished():
    a = LandingAutomaton(1, AutomatonConfig(commit_height_m=0.5))
    a.update(_telemetry(0), _flag(0), _estimate(0))
    assert a.update(_telemetry(1), _flag(1, safe=False), _estimate(1, height=0.3)) is None
    assert a.mode is FlightMode.LAND


def test_touchdown_then_wait_then_take_off_to_the_goal():
    a = LandingAutomaton(1, AutomatonConfig(wait_after_landing_s=2.0, has_goal=True))
    a.update(_telemetry(0), _flag(0), _estimate(0))
    landed = a.update(_telemetry(5, landed=True), _flag(5), _estimate(5, 0.0))
    assert landed is not None and landed.to_mode is FlightMode.LANDED
    assert a.update(_telemetry(6, landed=True), _flag(6), _estimate(6, 0.0)) is None
    takeoff = a.update(_telemetry(7, landed=True), _flag(7), _estimate(7, 0.0))
    assert takeoff is not None and takeoff.to_mode is FlightMode.TAKEOFF
    goal = a.reach_goal(9.0)
    assert goal is not None and goal.to_mode is FlightMode.GOAL


def test_without_a_goal_the_uav_stays_landed():
    a = LandingAutomaton(1, AutomatonConfig(has_goal=False))
    a.update(_telemetry(0), _flag(0), _estimate(0))
    a.update(_telemetry(5, landed=True), _flag(5), _estimate(5, 0.0))
    assert a.update(_telemetry(60, landed=True), _flag(60), _estimate(60, 0.0)) is None
    assert a.mode is FlightMode.LANDED


def _seen(t, height=5.0, age=0.0, valid=True):
    return TargetEstimate(t, "vision", (1, 0, -height), (0, 0, 0), (0, 0, 0), 0, 0, valid, age)


def test_a_descent_on_a_stale_prediction_goes_back_to_hover_track_and_resumes():
    a = LandingAutomaton(1, AutomatonConfig(lost_in_land_s=0.6, final_height_m=0.5))
    a.update(_telemetry(0), _flag(0), _seen(0))
    assert a.mode is FlightMode.LAND
    assert a.update(_telemetry(1), _flag(1), _seen(1, height=3.0, age=0.5)) is None
    back = a.update(_telemetry(2), _flag(2), _seen(2, height=3.0, age=0.7))
    assert back is not None and back.to_mode is FlightMode.HOVER_TRACK
    assert back.reason == "abort: target lost"
    # Valid but not yet fresh: it waits for a new fix before descending again.
    assert a.update(_telemetry(3), _flag(3), _seen(3, age=0.5)) is None
    again = a.update(_telemetry(4), _flag(4), _seen(4, age=0.0))
    assert again is not None and again.to_mode is FlightMode.LAND


def test_in_the_last_half_metre_a_lost_target_does_not_stop_the_descent():
    a = LandingAutomaton(1, AutomatonConfig(lost_in_land_s=0.6, final_height_m=0.5))
    a.update(_telemetry(0), _flag(0), _seen(0))
    assert a.update(_telemetry(1), _flag(1), _seen(1, height=0.4, age=1.2)) is None
    assert a.mode is FlightMode.LAND


def test_a_target_lost_for_too_long_aborts_the_landing_with_the_reason():
    a = LandingAutomaton(1, AutomatonConfig(lost_abort_s=10.0))
    a.update(_telemetry(0), _flag(0), _seen(0))
    assert a.update(_telemetry(1), _flag(1), None) is not None  # back to hover-track
    for t in range(2, 11):
        assert a.update(_telemetry(t), _flag(t), _seen(t, age=t, valid=False)) is None
    aborted = a.update(_telemetry(11), _flag(11), _seen(11, age=11, valid=False))
    assert aborted is not None and aborted.to_mode is FlightMode.ABORTED
    assert a.abort_reason == "target lost for 10 s"
    assert a.update(_telemetry(12), _flag(12), _seen(12)) is None  # aborted stays aborted


def _run_until_aborted(a, flag_at, estimate_at, until_s):
    for t in range(int(until_s) + 1):
        switched = a.update(_telemetry(t), flag_at(t), estimate_at(t))
        if switched is not None and switched.to_mode is FlightMode.ABORTED:
            return t
    return None


def test_a_silent_rover_ends_the_wait_after_rover_silent_abort_s():
    a = LandingAutomaton(1, AutomatonConfig(rover_silent_abort_s=15.0))
    # Heard at t = 0..4, then nothing: the abort comes 15 s after the last flag.
    t = _run_until_aborted(a, lambda t: _flag(t, cleared=2) if t < 5 else None, _seen, 60)
    assert t == 20
    assert a.abort_condition is Condition.ROVER_LINK_SILENT_LONG
    assert a.abort_reason == "no word from the rover for 15 s"


def test_a_rover_unsafe_without_a_break_ends_the_wait_but_a_break_resets_it():
    a = LandingAutomaton(1, AutomatonConfig(rover_unsafe_abort_s=30.0))
    # Unsafe, one safe cycle at t = 20, unsafe again: 30 s counted from t = 21.
    flags = lambda t: _flag(t, safe=(t == 20), cleared=2)  # noqa: E731
    assert _run_until_aborted(a, flags, _seen, 100) == 51
    assert a.abort_condition is Condition.ROVER_UNSAFE_LONG


def test_waiting_is_bounded_by_max_wait_s():
    a = LandingAutomaton(1, AutomatonConfig(max_wait_s=100.0))
    assert _run_until_aborted(a, lambda t: _flag(t, cleared=2), _seen, 200) == 100
    assert a.abort_condition is Condition.WAITED_TOO_LONG


def _low(t, height, vz, landed=False):
    """The descent's last centimetres: estimated height and vertical speed."""
    telemetry = VehicleTelemetry(t, (0, 0, height), (0, 0, vz), 0, 0, 0, landed=landed)
    estimate = TargetEstimate(t, "vision", (0, 0, -height), (0, 0, -vz), (0, 0, 0), 0, 0)
    return telemetry, estimate


def _descending(cfg: AutomatonConfig) -> LandingAutomaton:
    a = LandingAutomaton(1, cfg)
    a.update(_telemetry(0), _flag(0), _estimate(0))
    assert a.mode is FlightMode.LAND
    return a


def test_a_descent_stopped_low_over_the_pad_is_a_touchdown():
    a = _descending(AutomatonConfig(touch_height_m=0.3, touch_rest_s=0.2))
    for i in range(12):
        telemetry, estimate = _low(1 + 0.02 * i, 0.05, -0.02)
        transition = a.update(telemetry, _flag(telemetry.t_s), estimate)
        if transition is not None:
            break
    assert transition is not None and transition.to_mode is FlightMode.LANDED
    assert transition.reason == "touchdown: the descent stopped on the pad"


def test_climbing_before_px4_confirms_the_touchdown_flies_the_descent_again():
    """Spooling down from a float in ground effect: it rose, then fell at 1 m/s (before)."""
    a = _descending(
        AutomatonConfig(touch_height_m=0.3, touch_rest_s=0.2, touch_rise_mps=0.1, touch_rise_s=0.1)
    )
    t = 1.0
    while a.mode is FlightMode.LAND:
        telemetry, estimate = _low(t, 0.05, 0.0)
        a.update(telemetry, _flag(t), estimate)
        t += 0.02
    assert a.mode is FlightMode.LANDED
    telemetry, estimate = _low(t, 0.07, 0.05)  # below the threshold
    assert a.update(telemetry, _flag(t), estimate) is None
    for i in range(1, 5):  # a bounce: up for less than touch_rise_s
        telemetry, estimate = _low(t + 0.02 * i, 0.07, 0.3)
        assert a.update(telemetry, _flag(telemetry.t_s), estimate) is None
    telemetry, estimate = _low(t + 0.1, 0.07, 0.0)
    assert a.update(telemetry, _flag(t + 0.1), estimate) is None
    t += 0.12
    for i in range(6):
        telemetry, estimate = _low(t + 0.02 * i, 0.09, 0.3)
        back = a.update(telemetry, _flag(telemetry.t_s), estimate)
        if back is not None:
            break
    assert back is not None and back.to_mode is FlightMode.LAND
    assert back.reason == "touchdown not confirmed: climbing"
    # The climb's stop 0.2 m up looks like a rest for a moment; spooled down there, a UAV
    # fell onto (and off) a pad turning under it at 2 m/s. The next rest must last 1 s.
    t += 0.2
    for i in range(45):
        telemetry, estimate = _low(t + 0.02 * i, 0.2, 0.0)
        assert a.update(telemetry, _flag(telemetry.t_s), estimate) is None
    rested = None
    for i in range(45, 60):  # a float that stays: a rest (PX4 may never speak over it)
        telemetry, estimate = _low(t + 0.02 * i, 0.2, 0.0)
        rested = rested or a.update(telemetry, _flag(telemetry.t_s), estimate)
    assert rested is not None and rested.to_mode is FlightMode.LANDED


def test_once_px4_has_landed_a_bounce_does_not_restart_the_descent():
    a = _descending(AutomatonConfig(has_goal=False))
    telemetry, estimate = _low(1.0, 0.0, 0.0, landed=True)
    assert a.update(telemetry, _flag(1.0), estimate).to_mode is FlightMode.LANDED
    telemetry, estimate = _low(1.02, 0.02, 0.4, landed=False)
    assert a.update(telemetry, _flag(1.02), estimate) is None
    assert a.mode is FlightMode.LANDED


def _off(t, height, rel_xy, rel_v_xy=(0.0, 0.0), vz=-0.4):
    telemetry = VehicleTelemetry(t, (0, 0, height), (0, 0, vz), 0, 0, 0)
    estimate = TargetEstimate(
        t, "cooperative", (*rel_xy, -height), (*rel_v_xy, -vz), (0, 0, 0), 0, 0
    )
    return telemetry, estimate


def test_low_in_the_descent_a_pad_that_will_be_missed_is_gone_around():
    """The staircase corners: the rover turns faster than the UAV can follow, low down."""
    cfg = AutomatonConfig(commit_height_m=0.5, miss_radius_m=0.45, miss_lookahead_s=0.3)
    a = _descending(cfg)
    # Centred, or off but closing: the descent goes on.
    assert a.update(*_with_flag(_off(1.0, 0.4, (0.1, 0.0)))) is None
    assert a.update(*_with_flag(_off(1.02, 0.4, (0.5, 0.0), (-0.5, 0.0)))) is None
    # Above commit height the glide cone and the other aborts decide, not this.
    assert a.update(*_with_flag(_off(1.04, 0.8, (0.9, 0.0)))) is None
    # Low, and the pad 0.6 m away and drifting off: go around.
    back = a.update(*_with_flag(_off(1.06, 0.3, (0.5, 0.0), (0.5, 0.0))))
    assert back is not None and back.to_mode is FlightMode.HOVER_TRACK
    assert back.reason == "abort: missing the pad"


def test_a_uav_that_has_stopped_sinking_is_not_lifted_off_the_pad_edge():
    a = _descending(AutomatonConfig(commit_height_m=0.5, miss_radius_m=0.45))
    assert a.update(*_with_flag(_off(1.0, 0.2, (0.55, 0.0), vz=0.0))) is None
    assert a.mode is FlightMode.LAND


def _with_flag(pair):
    telemetry, estimate = pair
    return telemetry, _flag(telemetry.t_s), estimate


def test_a_uav_on_the_pad_with_the_autopilots_velocity_noise_is_resting():
    """SPEC §5.6's velocity: 0.05 m/s white and as much bias. Sample by sample, a UAV
    standing on the pad read below −0.1 m/s every few cycles and never rested (the field
    campaign's staircase at 5 m/s, seed 10, slid off as a corner came); low-passed, it does."""
    rng = np.random.default_rng(3)
    a = _descending(AutomatonConfig(touch_height_m=0.3, touch_rest_s=0.2))
    rested_at = None
    for i in range(100):
        t = 1.0 + 0.02 * i
        telemetry, estimate = _low(t, 0.03, -0.05 + rng.normal(0.0, 0.05))
        if a.update(telemetry, _flag(t), estimate) is not None:
            rested_at = t
            break
    assert a.mode is FlightMode.LANDED and rested_at is not None and rested_at < 1.5


def test_a_descent_at_the_touchdown_speed_with_the_same_noise_is_not_resting():
    rng = np.random.default_rng(4)
    a = _descending(AutomatonConfig(touch_height_m=0.3, touch_rest_s=0.2))
    for i in range(100):
        t = 1.0 + 0.02 * i
        telemetry, estimate = _low(t, 0.25, -0.35 + rng.normal(0.0, 0.05))
        assert a.update(telemetry, _flag(t), estimate) is None
    assert a.mode is FlightMode.LAND


def test_a_uav_rising_off_a_float_is_not_resting():
    """Rising 0.15 m/s 10 cm up (a float's lift-off) is no rest: spooled down there, the
    field campaign's road at 3 m/s (seed 14) met the pad at 1.0 m/s."""
    a = _descending(AutomatonConfig(touch_height_m=0.3, touch_rest_s=0.2))
    for i in range(50):
        t = 1.0 + 0.02 * i
        telemetry, estimate = _low(t, 0.1, 0.15)
        assert a.update(telemetry, _flag(t), estimate) is None
    assert a.mode is FlightMode.LAND
