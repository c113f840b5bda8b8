"""The rover's landing schedule (paper §VI) as a pure state machine, driven on a fake clock."""

import math

import pytest

from emulator.rover_motion import RoverMotion
from emulator.scenario import RoverSpec, WaypointPath
from rover_link.coordinator import RoverCoordinator
from rover_link.coordinator_state import CoordinatorState
from rover_link.landing_policy import SafetyThresholds
from rover_link.landing_queue import LandingQueue
from rover_link.messages import RoverState, UavPhase, UavStatus

DT = 0.1
ALWAYS = SafetyThresholds(policy="always")
STRAIGHT = SafetyThresholds(policy="straight-only", settle_s=1.0)


def _straight(t_s):
    return RoverState(t_s, (t_s, 0.0, 0.4), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)


class _Run:
    """Drives a coordinator at 10 Hz with a rover driving straight, like the daemon does."""

    def __init__(self, coordinator, rover=_straight):
        self.c = coordinator
        self.rover = rover
        self.t = 0.0
        self.flag = None

    def step(self, seconds=DT, reports=(), rover=True):
        for _ in range(max(1, round(seconds / DT))):
            self.t = round(self.t + DT, 9)
            if rover:
                self.c.on_rover_state(self.rover(self.t), self.t)
            for uav, phase in reports:
                self.c.on_status(UavStatus(self.t, uav, phase), self.t)
            self.flag = self.c.tick(self.t)
        return self.flag

    def report(self, uav, phase):
        self.c.on_status(UavStatus(self.t, uav, phase), self.t)
        return self.step()


def test_one_uav_is_cleared_at_a_time_and_the_queue_advances_after_it_leaves_the_pad():
    run = _Run(RoverCoordinator(ALWAYS, [2, 1], landing_timeout_s=30))
    flag = run.step()
    assert (flag.safe, flag.cleared_uav_id, flag.queue) == (True, 1, (1, 2))
    assert run.report(1, UavPhase.LANDING).cleared_uav_id == 1
    assert run.report(1, UavPhase.LANDED).cleared_uav_id == 1  # on the pad: it holds it
    flag = run.step(5.0, reports=[(1, UavPhase.LANDED), (2, UavPhase.WAITING)])
    assert flag.cleared_uav_id == 1  # repeated reports change nothing
    flag = run.report(1, UavPhase.TAKING_OFF)
    assert flag.cleared_uav_id == 1  # climbing out above the pad: still its airspace
    flag = run.report(1, UavPhase.DONE)
    assert (flag.cleared_uav_id, flag.queue) == (2, (2,))
    assert run.c.queue.landed_order == [1]


def test_flag_seq_rises_every_cycle():
    run = _Run(RoverCoordinator(ALWAYS, [1], landing_timeout_s=30))
    seqs = [run.step().seq for _ in range(3)]
    assert seqs == [1, 2, 3]


def test_a_uav_that_never_lands_goes_to_the_back_and_the_next_is_cleared():
    run = _Run(RoverCoordinator(ALWAYS, [1, 2, 3], landing_timeout_s=5.0))
    assert run.step(4.8, reports=[(1, UavPhase.LANDING)]).cleared_uav_id == 1
    flag = run.step(0.4, reports=[(1, UavPhase.LANDING)])
    assert (flag.cleared_uav_id, flag.queue) == (2, (2, 3, 1))
    events = [(e.uav_id, e.what) for e in run.c.drain_events()]
    assert (1, "landing timeout: back of the queue") in events
    assert (2, "cleared to land") in events
    # UAV 2 gets its full time, not what was left of UAV 1's.
    assert run.step(4.8).cleared_uav_id == 2


def test_the_landing_timeout_counts_only_safe_time():
    """While the rover turns the cleared UAV must hold: that is not its fault."""
    turning = {"on": False}

    def rover(t_s):
        yaw_rate = math.radians(20) if turning["on"] else 0.0
        return RoverState(t_s, (t_s, 0.0, 0.4), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, yaw_rate)

    instant = SafetyThresholds(policy="straight-only", settle_s=0.0)
    run = _Run(RoverCoordinator(instant, [1, 2], landing_timeout_s=3.0), rover)
    assert run.step(2.0).safe  # ~2 s of safe flag
    turning["on"] = True
    flag = run.step(10.0)  # four times the timeout in wall time, none of it safe
    assert not flag.safe and flag.cleared_uav_id == 1
    turning["on"] = False
    assert run.step(0.8).cleared_uav_id == 1  # 2.7 s of safe time so far
    assert run.step(0.5).cleared_uav_id == 2


def test_a_lone_uav_that_times_out_is_cleared_again_with_a_fresh_clock():
    run = _Run(RoverCoordinator(ALWAYS, [4], landing_timeout_s=2.0))
    run.step(2.5)
    events = [e.what for e in run.c.drain_events()]
    assert events.count("cleared to land") == 2
    assert run.flag.cleared_uav_id == 4


def test_an_aborting_uav_goes_to_the_back_once():
    run = _Run(RoverCoordinator(ALWAYS, [1, 2], landing_timeout_s=30))
    run.step()
    flag = run.step(1.0, reports=[(1, UavPhase.ABORTED)])
    assert flag.queue == (2, 1)  # ten ABORTED reports, one move
    assert run.report(1, UavPhase.APPROACHING).cleared_uav_id == 2


def test_an_abort_from_a_uav_that_is_not_cleared_changes_nothing():
    run = _Run(RoverCoordinator(ALWAYS, [1, 2], landing_timeout_s=30))
    assert run.report(2, UavPhase.ABORTED).queue == (1, 2)


def test_a_uav_on_the_pad_without_clearance_holds_the_pad():
    run = _Run(RoverCoordinator(ALWAYS, [1, 2], landing_timeout_s=30))
    flag = run.report(2, UavPhase.LANDED)
    assert (flag.cleared_uav_id, flag.queue) == (2, (2, 1))
    assert run.report(2, UavPhase.DONE).cleared_uav_id == 1


def test_a_uav_done_without_landing_leaves_the_queue():
    run = _Run(RoverCoordinator(ALWAYS, [1, 2], landing_timeout_s=30))
    assert run.report(1, UavPhase.DONE).queue == (2,)
    assert run.report(2, UavPhase.DONE).cleared_uav_id is None


def test_status_from_an_unknown_uav_is_ignored():
    run = _Run(RoverCoordinator(ALWAYS, [1], landing_timeout_s=30))
    assert run.report(9, UavPhase.LANDED).queue == (1,)
    assert "not in [queue] uav_ids" in run.c.drain_events()[-2].what


def test_the_flag_drops_on_a_turn_and_returns_after_settling():
    motion = RoverMotion(RoverSpec(WaypointPath(((0, 0), (20, 0), (20, 40)), False, 2.0), 2.0))
    coordinator = RoverCoordinator(STRAIGHT, [1], landing_timeout_s=30)
    flags = []
    for k in range(1, 400):
        t = k * 0.05
        state = motion.state_at(t)
        coordinator.on_rover_state(state, t)
        flags.append((t, abs(state.yaw_rate_radps), coordinator.tick(t).safe))
    in_turn = [safe for _, yaw_rate, safe in flags if yaw_rate > math.radians(3)]
    assert in_turn and not any(in_turn)
    assert any(safe for t, _, safe in flags if 2.0 < t < 8.0)  # the first straight leg
    assert all(safe for t, _, safe in flags if t > 17.0)  # settled on the second leg
    first_unsafe = next(t for t, _, safe in flags if t > 2.0 and not safe)
    assert 8.0 < first_unsafe < 10.5  # the corner is 10 m (5 s) in, rounded over 2 m


def test_a_rover_that_goes_silent_makes_landing_unsafe_and_must_settle_again():
    run = _Run(RoverCoordinator(STRAIGHT, [1], landing_timeout_s=30))
    assert run.step(1.5).safe
    assert run.step(0.4, rover=False).safe  # within max_age
    assert not run.step(0.3, rover=False).safe
    assert run.c.rover_state(run.t) is None
    assert not run.step(0.5).safe  # back, but not yet settled for 1 s
    assert run.step(0.7).safe


def test_coordinator_refuses_an_empty_or_duplicate_queue():
    with pytest.raises(ValueError):
        RoverCoordinator(ALWAYS, [], landing_timeout_s=30)
    with pytest.raises(ValueError):
        RoverCoordinator(ALWAYS, [1, 1], landing_timeout_s=30)


def test_queue_reorders_keep_everyone_once():
    queue = LandingQueue([1, 2, 3])
    queue.send_to_back(1)
    assert queue.order == (2, 3, 1)
    queue.move_to_front(1)
    assert queue.order == (1, 2, 3)
    queue.release(1)
    queue.move_to_front(1)  # released, yet found on the pad
    assert queue.order == (1, 2, 3)
    queue.send_to_back(9)
    assert queue.order == (1, 2, 3)


# -- engage (issue 12.1) and restarts (issue 12.6) ----------------------------------------------


def test_nobody_is_engaged_until_the_operator_says_so_and_a_handover_disengages():
    run = _Run(RoverCoordinator(ALWAYS, [1, 2], landing_timeout_s=30))
    assert run.step().engaged_uav_ids == ()
    run.c.engage([2, 1], run.t)
    assert run.step().engaged_uav_ids == (1, 2)
    assert run.report(1, UavPhase.HANDED_OVER).engaged_uav_ids == (2,)
    run.c.disengage([2], run.t)
    assert run.step().engaged_uav_ids == ()
    with pytest.raises(ValueError, match=r"\[7\] are not in \[queue\] uav_ids"):
        run.c.engage([7], run.t)


def _restarted(coordinator, ids=(1, 2)):
    """A new coordinator from the old one's snapshot, through its JSON as the daemon stores it."""
    state = CoordinatorState.from_json(coordinator.snapshot().to_json())
    return RoverCoordinator(ALWAYS, ids, landing_timeout_s=30, restored=state)


def test_a_restart_never_clears_again_a_uav_that_landed_and_left():
    run = _Run(RoverCoordinator(ALWAYS, [1, 2], landing_timeout_s=30))
    run.c.engage([1, 2], run.t)
    run.step()
    run.report(1, UavPhase.LANDED)
    run.report(1, UavPhase.DONE)
    run.report(2, UavPhase.LANDING)  # mid-descent when the daemon dies
    restarted = _Run(_restarted(run.c))
    restarted.t = run.t + 3.0
    flag = restarted.step()  # UAV 1 reached its goal and is silent; UAV 2 not heard yet
    assert (flag.cleared_uav_id, flag.queue, flag.engaged_uav_ids) == (2, (2,), (1, 2))
    assert flag.seq > run.flag.seq
    assert restarted.c.queue.landed_order == [1]


def test_a_restart_resynchronises_from_the_reports_that_follow():
    run = _Run(RoverCoordinator(ALWAYS, [1, 2], landing_timeout_s=30))
    run.step()
    run.report(1, UavPhase.LANDED)  # on the pad when the daemon dies ...
    restarted = _Run(_restarted(run.c))
    restarted.t = run.t
    assert restarted.step().cleared_uav_id == 1
    assert restarted.report(1, UavPhase.LANDED).cleared_uav_id == 1  # ... no second landing
    assert restarted.c.queue.landed_order == [1]
    flag = restarted.report(1, UavPhase.DONE)  # ... and it left while the daemon was down
    assert (flag.cleared_uav_id, flag.queue) == (2, (2,))


def test_a_restored_schedule_keeps_the_landing_timeout_clock():
    run = _Run(RoverCoordinator(ALWAYS, [1, 2], landing_timeout_s=30))
    run.step(20.0)
    restarted = _Run(_restarted(run.c))
    restarted.t = run.t
    assert restarted.step(9.0).cleared_uav_id == 1
    assert restarted.step(1.5).cleared_uav_id == 2  # 30 s of safe flag in all


def test_a_restored_schedule_follows_a_changed_fleet():
    run = _Run(RoverCoordinator(ALWAYS, [1, 2], landing_timeout_s=30))
    run.c.engage([2], run.t)
    run.step()
    restarted = _Run(_restarted(run.c, ids=(2, 3)))
    flag = restarted.step()
    assert (flag.cleared_uav_id, flag.queue, flag.engaged_uav_ids) == (2, (2, 3), (2,))


@pytest.mark.parametrize(
    "text",
    [
        "",
        "[]",
        '{"version": 2}',
        '{"version": 1, "uav_ids": [1], "waiting": [9], "landed_order": [], "on_pad": [],'
        ' "engaged": [], "phases": {}, "cleared_safe_s": 0, "seq": 0}',
        '{"version": 1, "uav_ids": [1], "waiting": [1], "landed_order": [], "on_pad": [],'
        ' "engaged": [], "phases": {"1": "flying"}, "cleared_safe_s": 0, "seq": 0}',
        '{"version": 1, "uav_ids": [1], "waiting": [1], "landed_order": [], "on_pad": [],'
        ' "engaged": [], "phases": {}, "cleared_safe_s": -1, "seq": 0}',
        "[" * 5000,
    ],
)
def test_a_state_that_is_not_a_schedule_is_refused_in_one_line(text):
    with pytest.raises(ValueError) as caught:
        CoordinatorState.from_json(text)
    assert "\n" not in str(caught.value)
