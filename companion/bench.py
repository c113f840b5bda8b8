"""``companion bench``: the performance figures of SPEC §6, measured side by side in one run.

Ratios, not absolute times, are what the project promises: both sides of each
ratio run in the same process, interleaved, on the same inputs, so a noisy
shared machine slows both alike. Each figure is the median over repeats.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from companion.control.sdre_gains import care_gains, closed_form_gains
from companion.control.sdre_weights import R_DIAG, SdreWeights, q_of_state


def _median_time_us(fn: Callable[[], object], repeats: int, inner: int) -> float:
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(inner):
            fn()
        samples.append((time.perf_counter() - start) / inner * 1e6)
    return statistics.median(samples)


def random_error_states(count: int, seed: int = 0) -> np.ndarray:
    """Error states spread over a landing's range, including eq. 42's singular points."""
    rng = np.random.default_rng(seed)
    states = rng.normal(0.0, [5.0, 2.0, 5.0, 2.0, 5.0, 1.0, 0.5], size=(count, 7))
    states[::7, 0] = 0.0
    states[1::7, 2] = 1.0
    states[2::7, 4] = 0.0
    states[3::7, 0] = -1.0
    return states


def gain_rel_diff(fast: np.ndarray, ref: np.ndarray) -> float:
    """Largest relative difference on K's non-zero pattern; off it, relative to the largest gain."""
    pattern = fast != 0.0
    on = float(np.max(np.abs(fast[pattern] - ref[pattern]) / np.abs(fast[pattern])))
    off = float(np.max(np.abs(ref[~pattern]))) / float(np.max(np.abs(fast)))
    return max(on, off)


def bench_sdre(states: np.ndarray, repeats: int = 7) -> dict[str, float]:
    """One SDRE step = Q(X) + gains, closed form against scipy's CARE, same states."""
    weights = SdreWeights()
    qs = [q_of_state(x, weights) for x in states]
    worst = max(gain_rel_diff(closed_form_gains(q, R_DIAG), care_gains(q, R_DIAG)) for q in qs)
    index = iter(range(10**12))

    def closed_step() -> None:
        x = states[next(index) % len(states)]
        closed_form_gains(q_of_state(x, weights), R_DIAG)

    def care_step() -> None:
        x = states[next(index) % len(states)]
        care_gains(q_of_state(x, weights), R_DIAG)

    closed_us, care_us = [], []
    for _ in range(repeats):  # interleaved so drifts in machine load hit both
        closed_us.append(_median_time_us(closed_step, 1, 2000))
        care_us.append(_median_time_us(care_step, 1, 200))
    closed, care = statistics.median(closed_us), statistics.median(care_us)
    return {
        "sdre_closed_form_us": closed,
        "sdre_care_us": care,
        "sdre_speedup": care / closed,
        "gains_max_rel_diff": worst,
    }


def bench_emulator(scenario_path: str | None = None) -> dict[str, float | str]:
    """Simulated seconds per wall second of whole fast-mode landings.

    ``emulator_realtime_factor`` is the scenario's own estimator — by default
    vision, so camera rendering and detection are in it (issue 3 asks ≥ 20×);
    ``emulator_realtime_factor_truth`` is the same landing without a camera,
    for comparison. Each is the median of five runs after one warm-up.
    """
    from emulator.fast_runner import run_fast
    from emulator.scenario_loader import load_scenario, parse_scenario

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
    ratios: dict[str, list[float]] = {scenario.estimator: [], "truth": []}
    for estimator in ratios:
        # Warm-up, not measured: the first run in a process also builds the scenery
        # texture and the noise planes (once per process) and fills caches.
        run_fast(scenario, estimator)
    for _ in range(5):  # interleaved, as everywhere in the bench
        for estimator, samples in ratios.items():
            start = time.perf_counter()
            result, _ = run_fast(scenario, estimator)
            samples.append(result.sim_time_s / (time.perf_counter() - start))
    return {
        "emulator_realtime_factor": statistics.median(ratios[scenario.estimator]),
        "emulator_realtime_factor_truth": statistics.median(ratios["truth"]),
        "emulator_estimator": scenario.estimator,
    }


def run_bench(scenario_path: str | None = None) -> dict[str, Any]:
    from companion.vision_bench import bench_cycle, bench_detection

    figures: dict[str, Any] = {}
    figures.update(bench_sdre(random_error_states(200)))
    figures.update(bench_detection())
    figures.update(bench_cycle())
    figures.update(bench_emulator(scenario_path))
    return figures


def format_report(figures: dict[str, Any]) -> str:
    return "\n".join(
        [
            "SDRE step (Q(X) + gains):",
            f"  closed form     {figures['sdre_closed_form_us']:9.1f} µs",
            f"  scipy CARE      {figures['sdre_care_us']:9.1f} µs",
            f"  speed-up        {figures['sdre_speedup']:9.1f} ×   (SPEC §6: ≥ 30 ×)",
            f"  max rel. gain difference {figures['gains_max_rel_diff']:.2e}",
            "Target detection on the same 640×480 frame:",
            f"  red target      {figures['detect_ms']:9.3f} ms",
            f"  OpenCV ArUco    {figures['aruco_ms']:9.3f} ms",
            f"  ArUco / red     {figures['detect_vs_aruco']:9.2f} ×   (SPEC §6: ≥ 1 ×)",
            "Companion cycle with a frame (detect + estimate + control):",
            f"  cycle           {figures['cycle_ms']:9.3f} ms   "
            f"(frame period {figures['frame_period_ms']:.1f} ms)",
            "Emulator fast mode:",
            f"  real-time factor {figures['emulator_realtime_factor']:8.1f} ×   "
            f"(estimator {figures['emulator_estimator']}, SPEC: ≥ 20 ×)",
            f"  real-time factor {figures['emulator_realtime_factor_truth']:8.1f} ×   "
            "(estimator truth)",
        ]
    )
