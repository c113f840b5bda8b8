"""Keeping a vehicle's log folder within bounds: total size and age, oldest flights first.

Why: the field config records every flight (an SD card fills in weeks at a
few MB a minute), and a full card turns the recorder off mid-flight. So
before a flight starts its log, the folder's older logs are pruned: every
log older than ``max_age_days`` goes, then the oldest go until what is left
plus ``reserve_bytes`` (room for the flight about to start) fits in
``max_total_bytes``. Only the recorder's own files are touched
(``uav<ID>_<UTC>.mcap`` and their ``_NNN`` segments); anything else in the
folder is left alone, and a file that cannot be removed is reported and
skipped (pruning never stops a flight).
"""

from __future__ import annotations

import logging
import re
import time
from dataclasses import dataclass
from pathlib import Path

logger = logging.getLogger(__name__)

LOG_NAME = re.compile(r"^uav\d+_\d{8}T\d{6}Z(?:_\d{3})?\.mcap$")


@dataclass(frozen=True)
class Retention:
    """``[log] keep_total_mb`` and ``keep_days`` (None: no bound of that kind)."""

    max_total_bytes: int | None = None
    max_age_days: float | None = None


def flight_logs(folder: Path) -> list[Path]:
    """The recorder's files in ``folder``, oldest first (by modification time, then name)."""
    if not folder.is_dir():
        return []
    found = []
    for path in folder.iterdir():
        if LOG_NAME.match(path.name) and path.is_file():
            found.append((path.stat().st_mtime, path.name, path))
    return [p for _, _, p in sorted(found)]


def prune(
    folder: Path, retention: Retention, *, reserve_bytes: int = 0, now_s: float | None = None
) -> list[Path]:
    """Remove old logs as ``retention`` says; returns what was removed, oldest first."""
    now_s = time.time() if now_s is None else now_s
    removed: list[Path] = []
    remaining: list[tuple[Path, int]] = []
    for path in flight_logs(folder):
        stat = path.stat()
        too_old = (
            retention.max_age_days is not None
            and now_s - stat.st_mtime > retention.max_age_days * 86400.0
        )
        if too_old and _remove(path):
            removed.append(path)
        else:
            remaining.append((path, stat.st_size))
    if retention.max_total_bytes is not None:
        total = sum(size for _, size in remaining) + reserve_bytes
        for path, size in remaining:
            if total <= retention.max_total_bytes:
                break
            if _remove(path):
                removed.append(path)
                total -= size
    if removed:
        logger.info(
            "flight log retention: removed %d old log(s) from %s (%s)",
            len(removed),
            folder,
            ", ".join(p.name for p in removed[:5]) + (" …" if len(removed) > 5 else ""),
        )
    return removed


def _remove(path: Path) -> bool:
    try:
        path.unlink()
    except OSError as error:
        logger.error("flight log retention: could not remove %s (%s)", path, error)
        return False
    return True
