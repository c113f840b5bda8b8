"""`emulator bench --json` writes the SPEC §6 keys (the figures themselves are not asserted:
timings on a shared machine are measurements, not test outcomes)."""

import json
import math
import subprocess
import sys

SPEC_KEYS = (
    "sdre_closed_form_us",
    "sdre_care_us",
    "sdre_speedup",
    "gains_max_rel_diff",
    "detect_ms",
    "aruco_ms",
    "detect_vs_aruco",
    "cycle_ms",
    "emulator_realtime_factor",
)


def test_bench_json_has_the_spec_keys_and_consistent_ratios(tmp_path):
    out = tmp_path / "bench.json"
    done = subprocess.run(
        [sys.executable, "-m", "emulator", "bench", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    figures = json.loads(out.read_text())
    for key in SPEC_KEYS:
        assert isinstance(figures[key], float) and math.isfinite(figures[key]) and figures[key] > 0
    assert figures["gains_max_rel_diff"] < 1e-9  # the closed form is the CARE's solution
    assert figures["sdre_speedup"] == figures["sdre_care_us"] / figures["sdre_closed_form_us"]
    assert figures["detect_vs_aruco"] == figures["aruco_ms"] / figures["detect_ms"]
    assert "real-time factor" in done.stdout
    field = figures["emulator_realtime_factor_field"]
    assert figures["field_cost_ratio"] == figures["emulator_realtime_factor"] / field
    assert "field profile" in done.stdout
