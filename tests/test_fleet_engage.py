"""Fleet engage end to end in fast mode: the rover's operator engages, the companion flies.

The pilot does not touch the RC; the companion accepts the rover's engage
(``[engage] rover = true``); the operator engages UAV 1 on the rover daemon's
coordinator, the engaged list goes over the DBC-encoded link, the companion
sees its id appear, asks PX4 for Offboard and lands — and an id already
present when the companion starts is no engage.
"""

import dataclasses
from pathlib import Path

from companion.safety.supervisor import EngageConfig
from emulator.fast_runner import FastRun
from emulator.scenario_loader import load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios/paper-6b-straight-2mps.toml"


def _fleet_run(engage_at_s: float) -> FastRun:
    run = FastRun(dataclasses.replace(load_scenario(SCENARIO), estimator="truth"))
    for uav in run.uavs:
        uav.pilot.wants_engage = False  # the pilot's hands stay off the RC switch
        supervisor = uav.cycle.supervisor
        supervisor.config = dataclasses.replace(
            supervisor.config, engage=EngageConfig(rc=False, rover=True)
        )
    coordinator_tick = run.link.coordinator.tick

    def tick(now_s: float):
        if now_s >= engage_at_s and not run.link.coordinator.engaged:
            run.link.coordinator.engage([1], now_s)  # `rover-link engage 1`
        return coordinator_tick(now_s)

    run.link.coordinator.tick = tick  # type: ignore[method-assign]
    return run


def test_the_operators_engage_over_the_link_starts_the_landing():
    run = _fleet_run(engage_at_s=2.0)
    result, _ = run.run()
    (uav,) = result.uavs
    assert result.success and uav.outcome == "landed", (uav.outcome, uav.reason)
    supervisor = run.uavs[0].cycle.supervisor
    assert supervisor.engaged_by == "rover" and supervisor.engagements == 1
    assert uav.time_to_land_s is not None and uav.time_to_land_s > 2.0


def test_an_engage_already_listed_at_start_up_is_not_an_engage():
    run = _fleet_run(engage_at_s=0.0)  # in the very first flag the companion hears
    result, _ = run.run()
    (uav,) = result.uavs
    assert uav.outcome == "grounded" and not uav.landed
    assert run.uavs[0].autopilot.mode.name == "Position"
