"""Six UAVs, the queue's maximum, in a gusty crosswind: centres never closer than 2 m.

Issue 15's separation goal, checked at every control cycle of the whole run —
waiting at the stations, landing, taking off and flying to the goals — by the
referee (``min_separation_m``; closer than 1 m would already be a
``collision``). The truth estimator keeps the run short for CI; the README
quotes the cooperative estimator's figure for the same file.
"""

from pathlib import Path

from emulator.fast_runner import run_fast
from emulator.scenario_loader import load_scenario

SIX = Path(__file__).resolve().parents[1] / "scenarios/six-uav-crosswind.toml"


def test_six_uavs_in_a_gusty_crosswind_land_in_turn_and_stay_2_m_apart():
    scenario = load_scenario(SIX)
    assert len(scenario.uavs) == 6 and scenario.disturbance.gust_std_mps > 0
    result, _ = run_fast(scenario, "truth")
    assert result.success and result.unsafe == 0, [(u.outcome, u.reason) for u in result.uavs]
    assert result.landing_order == [1, 2, 3, 4, 5, 6]
    assert result.min_separation_m is not None and result.min_separation_m >= 2.0
