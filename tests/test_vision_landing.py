"""Vision in the loop, end to end in fast mode: rendered frames → detector → filter → SDRE.

The paper's Fig. 6 suite lands with the camera alone, also with pixel noise
and dropped frames; a camera blinded mid-descent makes the UAV stop, climb
back, find the pad again and land; blinded for good, the landing is aborted
with the reason in the result.
"""

import dataclasses
from pathlib import Path

import pytest

from companion.messages import FlightMode
from emulator.fast_runner import FastRun, run_fast
from emulator.scenario_loader import load_scenario

REPO = Path(__file__).resolve().parents[1]
FIG6 = sorted((REPO / "scenarios").glob("paper-6*.toml"))


def _with_disturbance(scenario, **changes):
    return dataclasses.replace(
        scenario, disturbance=dataclasses.replace(scenario.disturbance, **changes)
    )


@pytest.mark.parametrize("noisy", [False, True], ids=["clean", "noise1px-drop10pct"])
@pytest.mark.parametrize("path", FIG6, ids=[p.stem for p in FIG6])
def test_fig6_scenarios_land_with_vision_only(path, noisy):
    scenario = load_scenario(path)
    assert scenario.estimator == "vision"
    if noisy:
        scenario = _with_disturbance(scenario, pixel_noise_px=1.0, frame_dropout=0.1)
    result, trace = run_fast(scenario)
    uav = result.uavs[0]
    assert uav.landed, uav.reason
    assert uav.touchdown_error_m < 0.6
    assert uav.touchdown_rel_speed_mps <= 1.0
    emulated = trace.uavs[1]
    assert emulated.contact is not None


class _BlindedRun(FastRun):
    """Fast mode whose camera sees nothing (every frame dropped) from ``start_s`` to ``end_s``."""

    def __init__(self, scenario, start_s: float, end_s: float) -> None:
        super().__init__(scenario)
        for uav in self.uavs:
            capture = uav.capture

            def blinded(t_s, rover_now, capture=capture, uav=uav):
                capture(t_s, rover_now)
                if start_s <= t_s < end_s:
                    uav.pending_frame = None

            uav.capture = blinded


def test_a_camera_blinded_mid_descent_stops_climbs_reacquires_and_lands():
    scenario = load_scenario(REPO / "scenarios/paper-6b-straight-2mps.toml")
    run = _BlindedRun(scenario, 3.0, 5.0)
    result, trace = run.run()
    transitions = trace.uavs[1].transitions
    reasons = [(t.to_mode, t.reason) for t in transitions]
    assert (FlightMode.HOVER_TRACK, "abort: target lost") in reasons
    lost_at = next(t.t_s for t in transitions if t.reason == "abort: target lost")
    assert 3.0 < lost_at < 4.0
    resumed = [t for t in transitions if t.to_mode is FlightMode.LAND and t.t_s > lost_at]
    assert resumed and resumed[0].t_s >= 5.0  # only once the pad is seen again
    uav = result.uavs[0]
    assert uav.landed and uav.aborts == 1
    # While blind it did not keep descending: its height when the pad came back is
    # at least what it had when it stopped.
    trace_uav = trace.uavs[1]
    z_at = dict(zip(trace_uav.t_s, (p[2] for p in trace_uav.position_m), strict=True))
    stop_z = z_at[min(z_at, key=lambda t: abs(t - lost_at))]
    back_z = z_at[min(z_at, key=lambda t: abs(t - 5.0))]
    assert back_z >= stop_z - 0.2


def test_a_target_lost_for_good_aborts_the_landing_and_says_why():
    scenario = load_scenario(REPO / "scenarios/paper-6b-straight-2mps.toml")
    result, trace = _BlindedRun(scenario, 2.0, 1e9).run()
    uav = result.uavs[0]
    assert not result.success and not uav.landed
    assert uav.outcome == "aborted" and not uav.unsafe and result.unsafe == 0
    # The abort ends somewhere defined: PX4 Land at the rally point, clear of the rover.
    assert uav.reason.startswith("landing aborted: target lost for 10 s")
    assert "PX4 Land" in uav.reason
    data = result.to_json()["uavs"][0]
    assert data["outcome"] == "aborted" and "target lost" in data["reason"]
    assert trace.uavs[1].transitions[-1].to_mode is FlightMode.ABORTED
    assert trace.uavs[1].contact is not None  # down in the field, under PX4 Land
    assert result.sim_time_s < 60.0  # the run ends when PX4 has landed it, not at max_time_s
