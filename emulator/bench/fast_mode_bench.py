"""The fast-mode figure of ``emulator bench``: simulated seconds per wall second of landings."""

from __future__ import annotations

import statistics
import time
from dataclasses import replace

from emulator.fast_runner import run_fast
from emulator.realism import FIELD
from emulator.scenario_loader import load_scenario, parse_scenario


def bench_emulator(scenario_path: str | None = None) -> dict[str, float | str]:
    """Simulated seconds per wall second of whole fast-mode landings.

    ``emulator_realtime_factor`` is the scenario's own estimator — by default
    vision, so camera rendering and detection are in it (SPEC §6 asks ≥ 20×);
    ``emulator_realtime_factor_truth`` is the same landing without a camera,
    for comparison; ``emulator_realtime_factor_field`` the same landing in the
    field profile (SPEC §5.6), and ``field_cost_ratio`` the field's wall time
    per simulated second over the ideal's (issue 14 asks ≤ 1.5). Each is the
    median of five runs after one warm-up.
    """
    if scenario_path is not None:
        scenario = load_scenario(scenario_path)
    else:
        scenario = parse_scenario(
            {
                "name": "bench-straight-2mps",
                "estimator": "vision",
                "max_time_s": 60,
                "rover": {"speed_mps": 2.0, "path": {"kind": "straight"}},
                "uav": [{"id": 1, "offset_m": [-8, 0, 10]}],
            },
            "<bench>",
        )
    field = replace(scenario, realism=FIELD)
    runs = {"ideal": (scenario, None), "truth": (scenario, "truth"), "field": (field, None)}
    ratios: dict[str, list[float]] = {name: [] for name in runs}
    for run, estimator in runs.values():
        # Warm-up, not measured: the first run in a process also builds the scenery
        # textures and the noise planes (once per process) and fills caches.
        run_fast(run, estimator)
    for _ in range(5):  # interleaved, as everywhere in the bench
        for name, (run, estimator) in runs.items():
            start = time.perf_counter()
            result, _ = run_fast(run, estimator)
            ratios[name].append(result.sim_time_s / (time.perf_counter() - start))
    ideal, in_field = statistics.median(ratios["ideal"]), statistics.median(ratios["field"])
    return {
        "emulator_realtime_factor": ideal,
        "emulator_realtime_factor_truth": statistics.median(ratios["truth"]),
        "emulator_realtime_factor_field": in_field,
        "field_cost_ratio": ideal / in_field,
        "emulator_estimator": scenario.estimator,
    }
