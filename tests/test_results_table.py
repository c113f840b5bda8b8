"""scripts/results_table.py: README's table is flown, not typed; the script says what it flew.

One cheap scenario in both profiles through the script's own ``fly`` and ``table``: the cells
carry the scored figures of those runs, the time from clearance to touchdown among them.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location(
        "results_table", REPO / "scripts" / "results_table.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_table_shows_what_both_profiles_flew():
    script = _script()
    path = str(REPO / "scenarios" / "paper-6a-straight-1mps.toml")
    rows = [script.fly((path, profile, 0)) for profile in ("ideal", "field")]
    text = script.table(rows, [0])
    line = next(row for row in text.splitlines() if row.startswith("| paper-6a"))
    for row, cell in zip(rows, line.split(" | ")[1:], strict=True):
        (uav,) = row["uavs"]
        assert uav["landed"] and uav["unsafe"] == 0
        assert cell.startswith(f"{uav['touchdown_error_m']:.2f} m, ")
        cleared = uav["cleared_to_touchdown_s"]
        assert cleared is not None and 0 < cleared <= uav["time_to_land_s"]
        assert f"{cleared:.1f}/{cleared:.1f} s" in cell
    assert "ideal: 1/1 UAVs landed" in text and "field: 1/1 UAVs landed" in text
    assert "cleared → touchdown p50/p95" in text
