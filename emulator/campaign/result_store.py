"""One JSON record per finished run under ``OUT/runs/``, written the moment it arrives.

A record is written to a hidden temporary file and renamed into place, so a
campaign killed at any instant leaves only whole records; resuming runs
exactly the ids that have none. Records are keyed by run id (a hash of the
scenario), so they stay valid however the campaign is ordered or split.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

STATUS_OK = "ok"
"""The run finished (landed or not); ``result`` holds the SPEC §5.3 result JSON."""
STATUS_ERROR = "error"
"""The run raised: ``error`` says what; no result."""
STATUS_CRASHED = "crashed"
"""The worker running it died (or dask gave up on it); no result."""


class ResultStore:
    """The ``runs/`` folder of a campaign's output directory."""

    def __init__(self, out_dir: str | Path) -> None:
        self.out_dir = Path(out_dir)
        self.runs_dir = self.out_dir / "runs"
        self.runs_dir.mkdir(parents=True, exist_ok=True)

    def path(self, run_id: str) -> Path:
        return self.runs_dir / f"{run_id}.json"

    def stored_ids(self) -> set[str]:
        return {p.stem for p in self.runs_dir.glob("*.json")}

    def missing(self, run_ids: Iterable[str], *, retry_failed: bool = False) -> list[str]:
        """Ids without a record (with ``retry_failed``, also those whose run raised or crashed)."""
        stored = self.stored_ids()
        out = []
        for run_id in dict.fromkeys(run_ids):
            if run_id not in stored or (retry_failed and self.load(run_id)["status"] != STATUS_OK):
                out.append(run_id)
        return out

    def save(self, record: Mapping[str, Any]) -> None:
        final = self.path(record["run_id"])
        tmp = final.with_name(f".{final.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(record, sort_keys=True) + "\n")
        os.replace(tmp, final)

    def load(self, run_id: str) -> dict[str, Any]:
        return json.loads(self.path(run_id).read_text())

    def load_all(self, run_ids: Iterable[str]) -> dict[str, dict[str, Any]]:
        """The stored records among ``run_ids`` (missing ones are simply absent)."""
        stored = self.stored_ids()
        return {rid: self.load(rid) for rid in dict.fromkeys(run_ids) if rid in stored}
