"""The field profile in fast mode: a pure function of scenario and seed, and the companion copes.

Each imperfection's magnitude is held by its own model's test
(``test_realism_*``); here the whole profile flies: deterministic for a
seed, different for another, the companion seeing the autopilot's estimate
and the rover's frame rather than the truth, and the paper's scenarios
landing in it with no unsafe outcome.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from emulator.fast_runner import FastRun, run_fast
from emulator.realism import FIELD
from emulator.scenario_loader import load_scenario

REPO = Path(__file__).resolve().parents[1]


def _field(name: str, seed: int = 0):
    scenario = load_scenario(REPO / "scenarios" / f"{name}.toml")
    return dataclasses.replace(scenario, realism=FIELD, seed=seed)


def _without_wall_time(result) -> str:
    data = result.to_json() if hasattr(result, "to_json") else dataclasses.asdict(result)
    data = json.loads(data) if isinstance(data, str) else data
    data.pop("wall_time_s", None)
    return json.dumps(data, sort_keys=True, default=str)


def test_the_field_profile_is_deterministic_for_a_seed_and_the_seed_matters():
    a, _ = run_fast(_field("paper-6b-straight-2mps", seed=3))
    b, _ = run_fast(_field("paper-6b-straight-2mps", seed=3))
    c, _ = run_fast(_field("paper-6b-straight-2mps", seed=4))
    assert _without_wall_time(a) == _without_wall_time(b)
    assert _without_wall_time(a) != _without_wall_time(c)


def test_in_the_field_the_companion_sees_the_estimate_and_the_rover_its_own_frame():
    run = FastRun(_field("paper-8c-sine-5m"))
    uav = run.uavs[0]
    truth = uav.autopilot.airframe.telemetry(0.0)
    seen = uav.autopilot.telemetry(0.0)
    offset = [s - t for s, t in zip(seen.position_m, truth.position_m, strict=True)]
    assert max(abs(v) for v in offset) > 1e-3  # GNSS and baro error, not the truth
    rover = run.rover_motion.state_at(0.0)
    heard = run.rover_broadcast(rover)
    assert abs(heard.position_m[0] - rover.position_m[0]) > 1.0  # its origin is 20 m away
    assert run.link.faults.link_loss == pytest.approx(FIELD.link_loss)
    assert run.link.faults.link_latency_s == pytest.approx(FIELD.link_latency_s)


# Three of the suite here (CI time: a field run costs seconds); scripts/results_table.py flies
# every scenario in both profiles. Fig. 6b, seed 0 once slid off the pad's edge after touching
# down, before PX4's land detector spoke: the companion now senses the touchdown itself.
@pytest.mark.parametrize(
    "name", ["paper-6b-straight-2mps", "paper-6e-staircase", "paper-8c-sine-5m"]
)
def test_paper_scenarios_land_in_the_field_with_nothing_unsafe(name):
    result, _ = run_fast(_field(name))
    assert result.unsafe == 0
    for uav in result.uavs:
        assert uav.landed, uav.reason
        assert uav.touchdown_error_m < 0.5
