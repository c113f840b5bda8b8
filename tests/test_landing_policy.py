"""The rover says 'safe' only on approximately straight stretches, with hysteresis."""

import math

import pytest

from emulator.rover_motion import RoverMotion
from emulator.scenario import RoverSpec, WaypointPath
from rover_link.landing_policy import LandingSafetyPolicy, SafetyThresholds
from rover_link.landing_queue import LandingQueue
from rover_link.messages import RoverState


def _state(t, yaw_rate=0.0, accel=(0.0, 0.0, 0.0), heading=0.0):
    return RoverState(t, (0.0, 0.0, 0.4), (1.0, 0.0, 0.0), accel, heading, yaw_rate)


def test_always_is_always_safe():
    policy = LandingSafetyPolicy(SafetyThresholds(policy="always"))
    assert policy.update(_state(0.0, yaw_rate=1.0))


def test_straight_only_needs_the_settle_time_and_drops_at_once():
    policy = LandingSafetyPolicy(SafetyThresholds(policy="straight-only", settle_s=1.0))
    assert not policy.update(_state(0.0))
    assert not policy.update(_state(0.9))
    assert policy.update(_state(1.0))
    assert not policy.update(_state(1.1, yaw_rate=math.radians(10)))
    assert not policy.update(_state(1.5))
    assert policy.update(_state(2.5))
    assert not policy.update(_state(2.6, accel=(0.0, 2.0, 0.0)))


def test_heading_restriction_allows_only_the_listed_sides():
    thresholds = SafetyThresholds(
        policy="straight-only", settle_s=0.0, headings_deg=(90.0, -90.0), heading_tolerance_deg=5
    )
    policy = LandingSafetyPolicy(thresholds)
    assert not policy.update(_state(0.0, heading=0.0))
    assert policy.update(_state(1.0, heading=math.radians(90 + 360)))
    assert policy.update(_state(2.0, heading=math.radians(-88)))


def test_unknown_policy_is_refused():
    with pytest.raises(ValueError, match="unknown landing policy"):
        LandingSafetyPolicy(SafetyThresholds(policy="sometimes"))


def test_square_path_is_unsafe_in_every_corner():
    motion = RoverMotion(
        RoverSpec(WaypointPath(((0, 0), (10, 0), (10, 10), (0, 10)), True, 1.0), speed_mps=1.0)
    )
    policy = LandingSafetyPolicy(SafetyThresholds(policy="straight-only", settle_s=0.5))
    for k in range(4000):
        state = motion.state_at(k * 0.01)
        safe = policy.update(state)
        if abs(state.yaw_rate_radps) > 0.1:
            assert not safe


def test_queue_clears_one_uav_at_a_time_in_id_order():
    queue = LandingQueue([3, 1, 2])
    assert queue.cleared == 1 and queue.order == (1, 2, 3)
    queue.landed(1)
    assert queue.cleared == 1  # still on the pad
    queue.release(1)
    assert queue.cleared == 2
    queue.release(2)
    queue.release(3)
    assert queue.cleared is None
    assert queue.landed_order == [1]
