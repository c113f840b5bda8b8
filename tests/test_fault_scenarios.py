"""Every injected fault ends in its defined safe action, and a fault that clears still lands.

Fast mode, each ``[faults]`` key of SPEC §5.5 (the companion restart is
hil-only: ``test_hil_faults``; the attacks' link-level checks are in
``test_link_attacks``). No run may end unsafe; the README's fault table
quotes these runs.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest

from emulator.fast_runner import EstimatorUnavailableError, FastRun, run_fast
from emulator.faults.schedule import FaultSpec
from emulator.scenario_loader import parse_scenario

REPO = Path(__file__).resolve().parents[1]


def scenario(name: str, faults: dict, **top):
    data = tomllib.loads((REPO / f"scenarios/{name}.toml").read_text())
    data["faults"] = faults
    data.update(top)
    return parse_scenario(data, f"{name} + {faults}")


def flown(name: str, faults: dict, **top):
    result, trace = run_fast(scenario(name, faults, **top))
    assert result.unsafe == 0, [(u.outcome, u.reason) for u in result.uavs]
    assert result.faults == faults
    return result, trace


S6A, S6B, S9A = "paper-6a-straight-1mps", "paper-6b-straight-2mps", "paper-9a-two-uav-straight"
CLEARING = {
    "brief camera freeze": (S6A, {"camera_freeze_at_s": 5.0, "camera_resume_at_s": 9.0}),
    "brief camera stop": (S6B, {"camera_stop_at_s": 3.0, "camera_resume_at_s": 5.0}),
    "lossy link": (S9A, {"link_loss": 0.2}),
    "late link": (S9A, {"link_latency_s": 0.05}),
    "brief link silence": (S6B, {"link_silent_at_s": 5.0, "link_silent_for_s": 3.0}),
    "brief unsafe flag": (S6B, {"rover_unsafe_at_s": 6.0, "rover_unsafe_for_s": 2.0}),
    "rover restart between landings": (S9A, {"rover_restart_at_s": 15.0}),
    "rover restart mid-descent": (S6B, {"rover_restart_at_s": 6.0}),
}


@pytest.mark.parametrize("case", list(CLEARING))
def test_a_fault_that_clears_in_time_still_lands(case):
    name, faults = CLEARING[case]
    result, _ = flown(name, faults)
    assert result.success, [(u.outcome, u.reason) for u in result.uavs]
    if len(result.uavs) > 1:
        assert result.landing_order == [1, 2]


def test_a_frozen_camera_is_caught_and_the_landing_ends_clear_of_the_rover():
    run = FastRun(scenario("paper-6a-straight-1mps", {"camera_freeze_at_s": 5.0}))
    result, trace = run.run()
    (uav,) = result.uavs
    assert result.unsafe == 0 and uav.outcome == "aborted"
    assert uav.reason.startswith("landing aborted: target lost for 10 s")
    assert run.uavs[0].cycle.frames.dropped > 100  # every repeated image refused
    assert trace.uavs[1].contact is not None  # PX4 landed it in the field, not on the pad


def test_a_stopped_camera_ends_in_a_landing_clear_of_the_rover():
    result, _ = flown("paper-6b-straight-2mps", {"camera_stop_at_s": 3.0})
    (uav,) = result.uavs
    assert uav.outcome == "aborted" and "PX4 Land" in uav.reason


def test_a_silent_rover_ends_at_the_rally_point_not_in_an_endless_hover():
    result, _ = flown("paper-6b-straight-2mps", {"link_silent_at_s": 5.0}, estimator="truth")
    (uav,) = result.uavs
    assert uav.outcome == "aborted" and "no word from the rover for 15 s" in uav.reason
    assert result.sim_time_s < 60.0


def test_a_rover_unsafe_for_ever_ends_at_the_rally_point():
    faults = {"rover_unsafe_at_s": 3.0}
    result, _ = flown("paper-6b-straight-2mps", faults, estimator="truth", max_time_s=200)
    (uav,) = result.uavs
    assert uav.outcome == "aborted" and "rover unsafe for 120 s" in uav.reason


def test_lost_telemetry_hands_the_vehicle_to_px4_hold():
    faults = {"telemetry_loss_at_s": 6.0, "telemetry_loss_for_s": 1.0}
    run = FastRun(scenario("paper-6b-straight-2mps", faults))
    result, _ = run.run()
    (uav,) = result.uavs
    assert result.unsafe == 0 and uav.outcome == "aborted"
    assert "telemetry stale" in uav.reason and "PX4 Hold" in uav.reason
    assert run.uavs[0].autopilot.mode.name == "Hold"


def test_a_pilot_takeover_is_let_go_at_once_and_for_good():
    run = FastRun(scenario("paper-6b-straight-2mps", {"pilot_takeover_at_s": 6.0}))
    result, _ = run.run()
    (uav,) = result.uavs
    assert result.unsafe == 0 and uav.outcome == "handed_over"
    autopilot = run.uavs[0].autopilot
    assert autopilot.mode.name == "Position"
    # The last setpoint reached PX4 within one control cycle of the pilot's switch.
    assert autopilot.offboard.last_t_s <= 6.0 + 0.021


def test_a_refused_offboard_leaves_the_uav_grounded_with_the_pilot():
    run = FastRun(scenario("paper-6b-straight-2mps", {"offboard_refused": True}))
    result, _ = run.run()
    (uav,) = result.uavs
    assert result.unsafe == 0 and uav.outcome == "grounded"
    assert run.uavs[0].autopilot.mode.name == "Position"


def test_refused_arming_keeps_the_uav_on_the_pad_and_nobody_lands_on_it():
    faults = {"arming_refused": True, "uav": [1]}
    result, _ = flown("paper-9a-two-uav-straight", faults, max_time_s=60)
    first, second = result.uavs
    assert first.outcome == "landed"
    assert second.outcome in ("timeout", "aborted") and not second.landed


def test_replayed_and_forged_rover_frames_are_refused_counted_and_everybody_lands():
    faults = {"replay_attack_at_s": 20.0, "forge_as_rover_at_s": 5.0}
    result, _ = flown(S9A, faults)
    assert result.success and result.landing_order == [1, 2]
    for uav in result.uavs:  # UAV 2's own files forged the flags: it refused them too
        assert uav.link_frames_replayed > 100 and uav.link_frames_forged > 0, uav
    rows = result.to_json()["uavs"]
    assert all(row["link_frames_replayed"] > 100 for row in rows)


def test_companion_restart_is_refused_in_fast_mode():
    with pytest.raises(EstimatorUnavailableError, match="hil only"):
        FastRun(scenario("paper-6b-straight-2mps", {"companion_restart_at_s": 5.0}))


def test_a_faulty_run_is_a_pure_function_of_scenario_and_seed():
    faults = {"link_loss": 0.2, "camera_freeze_at_s": 4.0, "camera_resume_at_s": 6.0}
    one = run_fast(scenario("paper-6b-straight-2mps", faults))[0].to_json()
    two = run_fast(scenario("paper-6b-straight-2mps", faults))[0].to_json()
    one.pop("wall_time_s"), two.pop("wall_time_s")
    assert one == two
    other_seed = run_fast(scenario("paper-6b-straight-2mps", faults, seed=1))[0].to_json()
    other_seed.pop("wall_time_s")
    assert other_seed != one


def test_every_fault_key_is_flown_here_or_in_its_own_test():
    flown_here = {key for _, faults in CLEARING.values() for key in faults}
    flown_here |= {
        "camera_freeze_at_s", "camera_stop_at_s", "link_silent_at_s", "rover_unsafe_at_s",
        "telemetry_loss_at_s", "telemetry_loss_for_s", "pilot_takeover_at_s",
        "offboard_refused", "arming_refused", "uav", "companion_restart_at_s",
    }  # fmt: skip
    flown_here |= {"replay_attack_at_s", "forge_as_rover_at_s"}  # the attacks test above
    keys = {f.name for f in dataclasses.fields(FaultSpec)}
    assert keys == flown_here
