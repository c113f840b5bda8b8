"""All the figures of ``emulator bench`` in one dict (the ``--json`` keys), and their report."""

from __future__ import annotations

from typing import Any

from emulator.bench.fast_mode_bench import bench_emulator
from emulator.bench.sdre_bench import bench_sdre, random_error_states
from emulator.bench.vision_bench import bench_cycle, bench_detection


def run_bench(scenario_path: str | None = None) -> dict[str, Any]:
    """Every figure of SPEC §6 (the keys ``--json`` writes), one stage after another."""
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
            f"  real-time factor {figures['emulator_realtime_factor_field']:8.1f} ×   "
            f"(field profile: {figures['field_cost_ratio']:.2f}× the ideal's cost, "
            "issue 14: ≤ 1.5 ×)",
        ]
    )
