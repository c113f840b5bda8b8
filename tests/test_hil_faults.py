"""Faults at the real boundaries, in real time: the MAVLink socket, the camera stream, processes.

Each test flies one hil run (separate companion and rover-daemon processes,
the real MAVSDK against the emulated PX4) with one ``[faults]`` key and
checks the defined safe action on the vehicle itself. Kept short: the fault
comes a few seconds after the engage (the services take ~5 s to start and be
engaged: scenario time counts from their launch), and the run ends once it has
settled.
"""

from __future__ import annotations

import asyncio
import tomllib
from pathlib import Path

import pytest

from emulator.hil_runner import HilRun
from emulator.scenario_loader import parse_scenario

REPO = Path(__file__).resolve().parents[1]


def scenario(name: str, faults: dict, **top):
    data = tomllib.loads((REPO / f"scenarios/{name}.toml").read_text())
    data.update({"faults": faults, "max_time_s": 45.0, **top})
    return parse_scenario(data, f"{name} + {faults}")


async def fly(run: HilRun, watch=None) -> dict:
    stop = asyncio.Event()
    watcher = asyncio.create_task(watch(run)) if watch is not None else None
    try:
        out = await asyncio.wait_for(run.run(stop), 120.0)
        # A real-time run that fails on a CI machine is gone with it: what the companion
        # and the rover daemon logged travels in the result for the assertion to print.
        out["log_tails"] = {
            path.name: path.read_text(errors="replace").splitlines()[-25:]
            for path in sorted(run.workdir.glob("*.log"))
        }
        return out
    finally:
        if watcher is not None:
            watcher.cancel()
            await asyncio.gather(watcher, return_exceptions=True)
        run.cleanup(keep=False)


@pytest.mark.asyncio
@pytest.mark.timeout(150)
async def test_hil_pilot_takeover_gets_not_one_more_setpoint():
    run = HilRun(
        scenario("paper-6b-straight-2mps", {"pilot_takeover_at_s": 9.0}, estimator="truth")
    )
    counts: dict[str, int] = {}

    async def watch(run: HilRun) -> None:
        # PX4's heartbeat (1 Hz) tells the companion; the run settles 3 s after the switch.
        while run.now_s() < 9.0 + 1.4 or not run.uavs:
            await asyncio.sleep(0.05)
        counts["after"] = run.uavs[0].vehicle.stats.setpoints
        await asyncio.sleep(1.4)
        counts["later"] = run.uavs[0].vehicle.stats.setpoints

    out = await fly(run, watch)
    (uav,) = out["uavs"]
    assert out["unsafe"] == 0 and uav["outcome"] == "handed_over", uav
    assert uav["engagement"] == "handed_over"
    assert counts["later"] == counts["after"] > 0
    assert run.uavs[0].vehicle.mode.name == "Position"  # nothing took it from the pilot


@pytest.mark.asyncio
@pytest.mark.timeout(150)
async def test_hil_telemetry_blackout_hands_the_vehicle_to_px4_hold():
    faults = {"telemetry_loss_at_s": 9.0, "telemetry_loss_for_s": 1.0}
    run = HilRun(scenario("paper-6b-straight-2mps", faults, estimator="truth"))
    out = await fly(run)
    (uav,) = out["uavs"]
    assert out["unsafe"] == 0 and uav["outcome"] == "aborted", uav
    assert "telemetry" in uav["reason"]
    assert run.uavs[0].vehicle.mode.name == "Hold"


@pytest.mark.asyncio
@pytest.mark.timeout(150)
async def test_hil_frozen_camera_and_replayed_forged_radio_still_land():
    # One vision run for the camera's and the attacker's faults: the camera re-delivers its
    # last image for 3 s; flags clearing UAV 1 are forged with its own key files; later every
    # datagram the radio carried so far is replayed.
    faults = {"camera_freeze_at_s": 9.0, "camera_resume_at_s": 12.0,
              "forge_as_rover_at_s": 8.0, "replay_attack_at_s": 14.0}  # fmt: skip
    run = HilRun(scenario("paper-6a-straight-1mps", faults, estimator="vision"))
    out = await fly(run)
    (uav,) = out["uavs"]
    assert out["unsafe"] == 0, uav
    assert uav["outcome"] == "landed", uav
    assert uav["link_frames_forged"] > 0 and uav["link_frames_replayed"] > 0, uav
    (relay,) = run._relays
    assert relay.replayed > 100


@pytest.mark.asyncio
@pytest.mark.timeout(150)
async def test_hil_companion_restart_starts_idle_until_the_pilot_engages_again():
    run = HilRun(
        scenario("paper-6b-straight-2mps", {"companion_restart_at_s": 5.0}, estimator="truth")
    )
    modes: list[str] = []

    async def watch(run: HilRun) -> None:
        while True:
            if run.uavs:
                modes.append(run.uavs[0].vehicle.mode.name)
            await asyncio.sleep(0.05)

    out = await fly(run, watch)
    (uav,) = out["uavs"]
    assert out["unsafe"] == 0, uav
    # The dead companion's stream stopped: PX4's offboard-loss failsafe left Offboard, and
    # only the pilot's second switch engaged the restarted service.
    left = modes.index("Offboard") + modes[modes.index("Offboard") :].index(
        next(m for m in modes[modes.index("Offboard") :] if m != "Offboard")
    )
    assert "Offboard" in modes[left:]
    assert run.uavs[0].pilot is not None and run.uavs[0].pilot.engages == 2
    assert uav["outcome"] == "landed", uav


@pytest.mark.asyncio
@pytest.mark.timeout(150)
async def test_hil_rover_restart_a_lossy_late_radio_and_a_brief_unsafe_rover_still_land():
    # One run for the rover's faults (real time is CI's scarcest resource): the daemon is
    # SIGKILLed and restarted from its state file, the radio loses and delays datagrams
    # through a relay, and the rover's feed stops for 2 s (the daemon then says unsafe).
    faults = {"link_loss": 0.2, "link_latency_s": 0.04, "rover_unsafe_at_s": 8.0,
              "rover_unsafe_for_s": 2.0, "rover_restart_at_s": 12.0}  # fmt: skip
    run = HilRun(scenario("paper-6b-straight-2mps", faults, estimator="truth"))
    out = await fly(run)
    (uav,) = out["uavs"]
    why = (uav["outcome"], uav["reason"], out["log_tails"])
    assert out["unsafe"] == 0 and uav["outcome"] == "landed", why
    assert out["rover_daemon_exit_status"] == 0  # the restarted daemon, stopped cleanly
    (relay,) = run._relays
    assert relay.dropped > 0 and relay.forwarded > 0  # the radio really lost datagrams
    assert "rover_restart" in run._done_faults
