"""Turns run records into the per-run table, the per-cell summary and ``summary.json``.

A run succeeds when every UAV landed (SPEC §5.3 ``success``); ``failed`` is
every other run, whether it timed out, touched down badly, raised or crashed
(SPEC §5.4). Success rates carry a 95 % Wilson score interval from
statsmodels' ``proportion_confint(method="wilson")`` (Wilson 1927), which
stays inside [0, 1] and is honest at 0 or 100 % where the normal
approximation collapses to a zero-width interval.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from statsmodels.stats.proportion import proportion_confint

from emulator.campaign.campaign_file import CampaignSpec
from emulator.campaign.result_store import STATUS_CRASHED, STATUS_ERROR
from emulator.campaign.variants import RunSpec

PERCENTILES = (50, 90, 95)


def value_label(value: Any) -> Any:
    """A table cell for a parameter value: numbers and strings as they are, the rest compact.

    A path table reads ``sine(amplitude_m=5, wavelength_m=20)`` so plots and
    the summary can group by it.
    """
    if isinstance(value, bool | int | float | str):
        return value
    if isinstance(value, Mapping):
        inner = ", ".join(f"{k}={_compact(v)}" for k, v in value.items() if k != "kind")
        return f"{value['kind']}({inner})" if "kind" in value else f"{{{inner}}}"
    return _compact(value)


def _compact(value: Any) -> str:
    return json.dumps(value, separators=(",", ":")) if not isinstance(value, str) else value


def run_rows(runs: Sequence[RunSpec], records: Mapping[str, Mapping[str, Any]]) -> pd.DataFrame:
    """One row per run in campaign order, with its parameters and result fields.

    Runs without a record yet (a campaign still going, or interrupted) are
    left out. Wall-clock time is not a column: the table is a pure function
    of the campaign, identical on every re-run.
    """
    rows = []
    for run in runs:
        record = records.get(run.run_id)
        if record is None:
            continue
        row: dict[str, Any] = {"run_id": run.run_id, "variant": run.variant, "cell": run.cell}
        row["seed"] = run.seed
        row.update({key: value_label(value) for key, value in run.params})
        row.update(_result_fields(record))
        rows.append(row)
    return pd.DataFrame(rows)


def _result_fields(record: Mapping[str, Any]) -> dict[str, Any]:
    result = record.get("result")
    fields: dict[str, Any] = {"status": record["status"], "error": record.get("error") or ""}
    if result is None:
        return {**fields, "success": False}
    uavs = result["uavs"]
    errors = [u["touchdown_error_m"] for u in uavs if u["landed"]]
    times = [u["time_to_land_s"] for u in uavs if u["landed"]]
    fields.update(
        success=bool(result["success"]),
        sim_time_s=result["sim_time_s"],
        uavs_landed=sum(bool(u["landed"]) for u in uavs),
        outcomes=";".join(str(u["outcome"]) for u in uavs),
        # The worst UAV decides a cooperative landing, so the row keeps the maximum.
        touchdown_error_max_m=max(errors) if errors else None,
        time_to_land_max_s=max(times) if times else None,
        touchdown_rel_speed_max_mps=max(
            (u["touchdown_rel_speed_mps"] for u in uavs if u["landed"]), default=None
        ),
        min_separation_m=result.get("min_separation_m"),
    )
    for u in uavs:
        prefix = f"uav{u['id']}"
        offset = u["touchdown_offset_m"] or [None, None]
        fields.update(
            {
                f"{prefix}_outcome": u["outcome"],
                f"{prefix}_touchdown_x_m": offset[0],
                f"{prefix}_touchdown_y_m": offset[1],
                f"{prefix}_touchdown_error_m": u["touchdown_error_m"],
                f"{prefix}_time_to_land_s": u["time_to_land_s"],
            }
        )
    return fields


def wilson(succeeded: int, runs: int) -> tuple[float, float] | None:
    """The 95 % Wilson score interval of a success rate (None without runs)."""
    if runs == 0:
        return None
    lo, hi = proportion_confint(succeeded, runs, alpha=0.05, method="wilson")
    return float(lo), float(hi)


def _percentiles(values: pd.Series) -> dict[str, float | None]:
    clean = values.dropna().to_numpy(dtype=float)
    if clean.size == 0:
        return {f"p{p}": None for p in PERCENTILES} | {"max": None}
    out: dict[str, float | None] = {
        f"p{p}": round(float(np.percentile(clean, p)), 4) for p in PERCENTILES
    }
    out["max"] = round(float(clean.max()), 4)
    return out


def group_stats(rows: pd.DataFrame) -> dict[str, Any]:
    """Counts, success rate with its Wilson interval, error and time-to-land percentiles."""
    runs = len(rows)
    succeeded = int(rows["success"].sum()) if runs else 0
    interval = wilson(succeeded, runs)
    stats: dict[str, Any] = {
        "runs": runs,
        "succeeded": succeeded,
        "failed": runs - succeeded,
        "errored": int((rows["status"] == STATUS_ERROR).sum()) if runs else 0,
        "crashed": int((rows["status"] == STATUS_CRASHED).sum()) if runs else 0,
        "success_rate": round(succeeded / runs, 4) if runs else None,
        "success_rate_wilson95": None if interval is None else [round(x, 4) for x in interval],
    }
    for column, name in (
        ("touchdown_error_max_m", "touchdown_error_m"),
        ("time_to_land_max_s", "time_to_land_s"),
    ):
        present = column in rows and runs
        stats[name] = _percentiles(rows[column] if present else pd.Series(dtype=float))
    return stats


def summary(
    spec: CampaignSpec,
    runs: Sequence[RunSpec],
    rows: pd.DataFrame,
    sessions: Sequence[Mapping[str, Any]],
) -> dict[str, Any]:
    """``summary.json`` (SPEC §5.4): totals, per sweep cell, per swept value, throughput."""
    complete = len(rows) == len(runs)
    out: dict[str, Any] = {
        "campaign": spec.name,
        "campaign_file": spec.source,
        "base": spec.base_source,
        "seeds": spec.seeds,
        "variants": len({run.variant for run in runs}),
        "planned_runs": len(runs),
        "complete": complete,
        **group_stats(rows),
        "cells": cell_table(spec, rows).to_dict(orient="records") if len(rows) else [],
        "by_parameter": {
            key: [
                {"value": value, **group_stats(group)}
                for value, group in rows.groupby(key, sort=False)
            ]
            for key in spec.swept_keys
        }
        if len(rows)
        else {},
        "throughput": throughput(sessions),
    }
    return out


def cell_table(spec: CampaignSpec, rows: pd.DataFrame) -> pd.DataFrame:
    """One row per sweep cell (random draws and seeds pooled), in grid order."""
    table = []
    for cell, group in rows.groupby("cell", sort=True):
        first = group.iloc[0]
        stats = group_stats(group)
        entry: dict[str, Any] = {"cell": int(cell)}
        entry.update({key: first[key] for key in spec.swept_keys})
        interval = stats["success_rate_wilson95"]
        entry.update(
            runs=stats["runs"],
            succeeded=stats["succeeded"],
            failed=stats["failed"],
            crashed=stats["crashed"] + stats["errored"],
            success_rate=stats["success_rate"],
            wilson95_lo=interval[0],
            wilson95_hi=interval[1],
            touchdown_error_p50_m=stats["touchdown_error_m"]["p50"],
            touchdown_error_p95_m=stats["touchdown_error_m"]["p95"],
            time_to_land_p50_s=stats["time_to_land_s"]["p50"],
            time_to_land_p95_s=stats["time_to_land_s"]["p95"],
        )
        table.append(entry)
    return pd.DataFrame(table)


def throughput(sessions: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Every invocation's runs/s, and runs/s per worker count over all its sessions.

    A campaign killed and resumed with the same worker count still gets one
    figure: total runs over total wall time of the sessions that flew them.
    """
    runs: dict[str, int] = {}
    wall: dict[str, float] = {}
    for session in sessions:
        if session.get("runs", 0) < 1 or not session.get("wall_time_s"):
            continue
        key = str(session["workers"])
        runs[key] = runs.get(key, 0) + int(session["runs"])
        wall[key] = wall.get(key, 0.0) + float(session["wall_time_s"])
    by_workers = {key: round(runs[key] / wall[key], 3) for key in sorted(runs, key=int)}
    return {"sessions": list(sessions), "runs_per_s_by_workers": by_workers}


def markdown_table(table: pd.DataFrame) -> str:
    """The per-cell table as GitHub markdown, for docs and the terminal."""
    if table.empty:
        return "(no runs)\n"
    columns = [c for c in table.columns if c != "cell"]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for _, row in table.iterrows():
        lines.append("| " + " | ".join(_fmt(row[c]) for c in columns) + " |")
    return "\n".join(lines) + "\n"


def _fmt(value: Any) -> str:
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return "–"
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)
