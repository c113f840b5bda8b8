"""The rover link in fast mode: the daemon's schedule and the companions' receivers over CAN.

Every message between the rover and the UAVs goes through the DBC encoding
onto a python-can virtual bus; these runs check the paper's §VI behaviour on
top: landing only where the rover says it is safe, one UAV at a time in the
order the rover keeps, no two UAVs close, and the cooperative estimator
falling back to the camera when the rover's state stops arriving.
"""

import dataclasses
from pathlib import Path

import pytest

from companion.messages import FlightMode
from emulator.fast_runner import FastRun, run_fast
from emulator.scenario_loader import load_scenario

REPO = Path(__file__).resolve().parents[1]
FIG8 = sorted((REPO / "scenarios").glob("paper-8*.toml"))
MULTI = [
    REPO / "scenarios" / name
    for name in (
        "paper-9a-two-uav-straight.toml",
        "paper-9b-two-uav-step.toml",
        "paper-10a-two-uav-rectangle.toml",
        "paper-10b-two-uav-sine.toml",
        "four-uav-straight.toml",
    )
]


def _land_intervals(trace):
    """(start, end) of each LAND stretch of one UAV, from its recorded modes."""
    intervals, start = [], None
    for t, mode in zip(trace.t_s, trace.mode, strict=True):
        if mode == FlightMode.LAND.value and start is None:
            start = t
        elif mode != FlightMode.LAND.value and start is not None:
            intervals.append((start, t))
            start = None
    if start is not None:
        intervals.append((start, trace.t_s[-1]))
    return intervals


@pytest.mark.parametrize("path", FIG8, ids=[p.stem for p in FIG8])
def test_fig8_maneuvering_rovers_land_cooperatively_on_straight_stretches_only(path):
    scenario = load_scenario(path)
    assert scenario.estimator == "cooperative" and scenario.landing.policy == "straight-only"
    result, trace = run_fast(scenario)
    uav = result.uavs[0]
    assert uav.landed, uav.reason
    # The descent that landed began on a safe flag (a straight stretch); a flag that
    # drops below the commit height no longer turns the UAV back, by design.
    last_land = [t for t in trace.uavs[1].transitions if t.to_mode is FlightMode.LAND][-1]
    index = {t: i for i, t in enumerate(trace.t_s)}[last_land.t_s]
    assert trace.landing_safe[index]
    assert not all(trace.landing_safe)  # the corners were unsafe: the policy did act
    assert uav.aborts >= 1  # and a descent was turned back by it


@pytest.mark.parametrize("path", MULTI, ids=[p.stem for p in MULTI])
def test_several_uavs_land_one_after_the_other_and_keep_apart(path):
    scenario = load_scenario(path)
    result, trace = run_fast(scenario)
    assert result.success, [u.reason for u in result.uavs]
    ids = [u.id for u in scenario.uavs]
    assert sorted(result.landing_order) == sorted(ids)
    assert result.min_separation_m >= 2.0
    intervals = [(a, b, uav) for uav in ids for a, b in _land_intervals(trace.uavs[uav])]
    for a0, a1, ua in intervals:
        for b0, b1, ub in intervals:
            if ua != ub:
                assert a1 <= b0 or b1 <= a0, f"UAV {ua} and {ub} both in LAND"
    touchdowns = {u.id: u.time_to_land_s for u in result.uavs}
    assert [uid for uid, _ in sorted(touchdowns.items(), key=lambda kv: kv[1])] == (
        result.landing_order
    )


def test_cooperative_runs_are_deterministic_through_the_bus():
    scenario = load_scenario(REPO / "scenarios/paper-9a-two-uav-straight.toml")
    first, _ = run_fast(scenario)
    second, _ = run_fast(scenario)
    a, b = first.to_json(), second.to_json()
    a.pop("wall_time_s"), b.pop("wall_time_s")
    assert a == b


class _NoRoverStateRun(FastRun):
    """The rover's state frames never reach the UAVs (flags still do): counts what they got."""

    def __init__(self, scenario) -> None:
        super().__init__(scenario)
        self.link.codec.encode_rover_state = lambda state, seq: []
        self.rover_inputs: list[object] = []

    def _rover_known(self, uav, truth, heard):
        known = super()._rover_known(uav, truth, heard)
        self.rover_inputs.append(known)
        return known


def test_cooperative_estimator_falls_back_to_vision_when_the_rover_state_is_silent():
    scenario = load_scenario(REPO / "scenarios/paper-6b-straight-2mps.toml")
    scenario = dataclasses.replace(scenario, estimator="cooperative")
    run = _NoRoverStateRun(scenario)
    result, _ = run.run()
    assert set(run.rover_inputs) == {None}  # nothing heard, nothing used
    assert result.uavs[0].landed
    assert run.link.stats.frames_to_uavs > 0 and run.link.stats.frames_to_rover > 0


def test_with_the_rover_state_heard_the_cooperative_estimator_uses_the_link_copy():
    scenario = load_scenario(REPO / "scenarios/paper-6b-straight-2mps.toml")
    scenario = dataclasses.replace(scenario, estimator="cooperative")
    run = _NoRoverStateRun.__mro__[1](scenario)  # plain FastRun
    seen = []
    original = run._rover_known

    def spy(uav, truth, heard):
        known = original(uav, truth, heard)
        seen.append((truth, known))
        return known

    run._rover_known = spy
    result, _ = run.run()
    assert result.uavs[0].landed
    heard = [(truth, known) for truth, known in seen if known is not None]
    assert len(heard) > 0.9 * len(seen)
    # What it used came off the bus, not from the truth: the rover's 10 Hz broadcast,
    # at most one period old, and quantised by the DBC scaling.
    assert any(known != truth for truth, known in heard)
    assert max(t.t_s - k.t_s for t, k in heard) <= 0.1 + 1e-3
    worst = max(
        abs(k.position_m[0] - run.rover_motion.state_at(k.t_s).position_m[0]) for _, k in heard
    )
    assert worst < 0.01
