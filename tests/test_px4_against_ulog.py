"""The emulated PX4's take-off and landing against a real PX4 SITL log (README's table).

The log (``../shared/data/px4-ulog/sample_px4_events.ulg``) is read with
pyulog; the emulation flies the same sequence with the log's parameters.
What PX4's rules fix must agree closely (where Hold starts, the landing
rate, the land detector's and the auto-disarm's delays); what PX4's
jerk-limited take-off trajectory shapes (not modelled) must stay near.
"""

from __future__ import annotations

import os

import pytest

pytest.importorskip("pyulog", reason="the test extra installs pyulog")

from emulator.px4.takeoff_comparison import compare, default_log


def test_take_off_and_landing_match_the_real_px4_log():
    log = default_log()
    if not log.exists():
        if os.environ.get("CI"):
            pytest.fail(f"{log} is missing: CI lays shared/ beside the checkout")
        pytest.skip(f"{log} is not here (it lives in the workspace's shared/)")
    real, emulated, params = compare(log)
    assert params["MIS_TAKEOFF_ALT"] == 2.5 and params["LNDMC_TRIG_TIME"] == 1.0
    assert emulated.hold_height_m == pytest.approx(real.hold_height_m, abs=0.1)
    assert emulated.descent_mps == pytest.approx(real.descent_mps, abs=0.08)
    assert emulated.contact_to_landed_s == pytest.approx(real.contact_to_landed_s, abs=0.1)
    assert emulated.landed_to_disarmed_s == pytest.approx(real.landed_to_disarmed_s, abs=0.1)
    assert emulated.command_to_liftoff_s == pytest.approx(real.command_to_liftoff_s, abs=1.5)
    assert emulated.command_to_2m_s == pytest.approx(real.command_to_2m_s, abs=2.5)
    assert 1.0 <= emulated.peak_climb_mps <= params["MPC_TKO_SPEED"] + 0.05
