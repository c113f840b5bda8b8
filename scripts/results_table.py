"""README's results table: every scenario in scenarios/, ideal and field profile, side by side.

A figure we publish is measured in the field profile as well as the ideal one
(README, Field realism); this flies both from the same files and seeds so the
table in README can be regenerated, not retyped:

    .venv/bin/python scripts/results_table.py              # seed 0, every scenario
    .venv/bin/python scripts/results_table.py --seeds 0 1 2 --workers 2 --json out/results.json

Each cell is the worst UAV of the scenario (largest touchdown error, largest
relative speed, the last touchdown), the p50/p95 over its UAVs of the time from
the rover's last clearance to touchdown, and the sum of aborted descents; a scenario
where some UAV did not land shows its outcome instead. The summary lines give
the p95 of every UAV's touchdown error over the suite and the count of unsafe
outcomes (SPEC §5.3), which must be zero.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from emulator.fast_runner import run_fast
from emulator.realism import FIELD, IDEAL
from emulator.scenario_loader import load_scenario

REPO = Path(__file__).resolve().parents[1]
PROFILES = {"ideal": IDEAL, "field": FIELD}


def fly(job: tuple[str, str, int]) -> dict:
    """One fast run; a process of its own so a campaign-sized table can use the cores."""
    path, profile, seed = job
    scenario = dataclasses.replace(load_scenario(Path(path)), realism=PROFILES[profile], seed=seed)
    result, _ = run_fast(scenario)
    return {
        "scenario": Path(path).stem,
        "profile": profile,
        "seed": seed,
        "uavs": [u.to_json() for u in result.uavs],
    }


def cell(runs: list[dict]) -> str:
    uavs = [u for run in runs for u in run["uavs"]]
    failed = sorted({u["outcome"] for u in uavs if not u["landed"]})
    if failed:
        landed = sum(u["landed"] for u in uavs)
        return f"{landed}/{len(uavs)} landed ({', '.join(failed)})"
    err = max(u["touchdown_error_m"] for u in uavs)
    speed = max(u["touchdown_rel_speed_mps"] for u in uavs)
    last = max(u["time_to_land_s"] for u in uavs)
    aborts = sum(u["aborts"] for u in uavs)
    return f"{err:.2f} m, {speed:.2f} m/s, {last:.1f} s, {_cleared(uavs)}, {aborts}"


def _cleared(uavs: list[dict]) -> str:
    """p50/p95 of the time from the rover's last clearance to touchdown (issue 15.5)."""
    times = [u["cleared_to_touchdown_s"] for u in uavs if u["cleared_to_touchdown_s"] is not None]
    if not times:
        return "—"
    return f"{np.percentile(times, 50):.1f}/{np.percentile(times, 95):.1f} s"


def table(rows: list[dict], seeds: list[int]) -> str:
    names = sorted({r["scenario"] for r in rows})
    by = {(r["scenario"], r["profile"]): [] for r in rows}
    for r in rows:
        by[(r["scenario"], r["profile"])].append(r)
    lines = [
        f"| scenario (seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, seeds))}) "
        "| ideal: error, rel. speed, last touchdown, cleared → touchdown p50/p95, aborts "
        "| field: the same |",
        "|---|---|---|",
    ]
    for name in names:
        lines.append(f"| {name} | {cell(by[(name, 'ideal')])} | {cell(by[(name, 'field')])} |")
    lines.append("")
    for profile in PROFILES:
        uavs = [u for r in rows if r["profile"] == profile for u in r["uavs"]]
        errors = [u["touchdown_error_m"] for u in uavs if u["landed"]]
        speeds = [u["touchdown_rel_speed_mps"] for u in uavs if u["landed"]]
        unsafe = sum(u["unsafe"] for u in uavs)
        lines.append(
            f"{profile}: {len(errors)}/{len(uavs)} UAVs landed, touchdown error p50 "
            f"{np.percentile(errors, 50):.2f} m, p95 {np.percentile(errors, 95):.2f} m, "
            f"max {max(errors):.2f} m; relative speed p95 {np.percentile(speeds, 95):.2f} m/s, "
            f"max {max(speeds):.2f} m/s; "
            f"cleared → touchdown p50/p95 {_cleared(uavs)}; unsafe {unsafe}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--only", default="", help="scenario names containing this")
    parser.add_argument("--json", type=Path, help="also write every UAV's result here")
    args = parser.parse_args(argv)
    paths = [p for p in sorted((REPO / "scenarios").glob("*.toml")) if args.only in p.stem]
    jobs = [(str(p), prof, s) for p in paths for prof in PROFILES for s in args.seeds]
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        rows = list(pool.map(fly, jobs))
    print(table(rows, args.seeds))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1))
    unsafe = sum(u["unsafe"] for r in rows for u in r["uavs"])
    return 1 if unsafe else 0


if __name__ == "__main__":
    sys.exit(main())
