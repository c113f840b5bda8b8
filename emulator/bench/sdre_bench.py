"""The SDRE figures of ``emulator bench``: the closed-form gains against scipy's CARE.

Both sides run in one process, interleaved, on the same error states (eq. 42's
singular points among them), so a load change on a shared machine hits both.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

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
