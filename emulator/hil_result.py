"""hil's result JSON: fast mode's (``RunResult``), plus what only a real-time run can tell.

The referee scores both modes the same way; hil adds, per UAV, what the
companion process said of itself in its ``--stats-json`` (its engagement,
its setpoint latency, the link frames it refused) and what the vehicle saw
(setpoints received, the process's exit status). The companion's own
account is read here, after every process has stopped.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from pathlib import Path
from typing import Any

from emulator.referee import CompanionEnd


def read_stats(path: Path | None) -> dict[str, Any]:
    """A companion's ``--stats-json`` ({} when it wrote none, or a torn one)."""
    if path is None or not path.exists():
        return {}
    with contextlib.suppress(ValueError, OSError):
        data = json.loads(path.read_text())
        return data if isinstance(data, dict) else {}
    return {}


def companion_end(
    stats: dict[str, Any],
    *,
    ever_offboard: bool,
    took_over: bool,
    restarting: bool,
    process: asyncio.subprocess.Process | None,
) -> CompanionEnd:
    """How the companion says it ended (its last process's stats), for the referee."""
    engaged = ever_offboard or bool(stats.get("engagements"))
    state = str(stats.get("engagement", "engaged" if engaged else "idle"))
    if took_over:
        state = "handed_over"
    reason = str(stats.get("reason", ""))
    if stats.get("abort_reason"):
        reason = f"landing aborted: {reason}"
    if restarting or process is None or process.returncode not in (0, None):
        reason = reason or f"companion exited with status {process and process.returncode}"
    return CompanionEnd(engaged, state, reason)


def add_hil_keys(
    row: dict[str, Any], stats: dict[str, Any], exit_status: int | None, setpoints: int
) -> None:
    """One UAV's row of the result JSON gets the keys only hil has."""
    row["companion_exit_status"] = exit_status
    row["setpoint_latency_p50_ms"] = stats.get("setpoint_latency_p50_ms")
    row["setpoint_latency_p99_ms"] = stats.get("setpoint_latency_p99_ms")
    row["setpoints_received"] = setpoints
    row["engagement"] = stats.get("engagement")
    refused = stats.get("link_refused") or {}
    row["link_frames_forged"] = sum(
        int(refused.get(k, 0)) for k in ("forged", "role", "unknown_sender")
    )
    row["link_frames_replayed"] = int(refused.get("replayed", 0)) + int(refused.get("stale", 0))


def worst_latencies(rows: list[dict[str, Any]]) -> tuple[float | None, float | None]:
    """The run's setpoint latency: the worst UAV's p50 and p99 (None when none measured)."""
    p50s = [r["setpoint_latency_p50_ms"] for r in rows if r["setpoint_latency_p50_ms"] is not None]
    p99s = [r["setpoint_latency_p99_ms"] for r in rows if r["setpoint_latency_p50_ms"] is not None]
    return (max(p50s) if p50s else None, max(p99s) if p99s else None)
