"""The rover's landing schedule as data: what survives a restart of the daemon (issue 12.6).

A restarted daemon that forgot its queue re-cleared a UAV that had already
landed and left (it never reports again once it reached its goal) and left a
UAV mid-descent without its clearance. So ``RoverCoordinator.snapshot()``
returns a ``CoordinatorState`` (the queue, who is on the pad, who landed, each
UAV's last phase, who is engaged, the landing-timeout clock, the flag's seq),
the daemon writes it atomically to its systemd state directory whenever it
changes, and a new coordinator starts from it (``RoverCoordinator(...,
restored=state)``); fast mode restarts the object the same way, without the file.

Nothing time-stamped by the rover's motion is kept: the rover's state is
stale after any restart, and the landing policy must settle again before the
flag says safe.

A file that cannot be read back is no state: ``load_state`` raises
``StateFileError`` naming the file, and the daemon logs it, moves it aside
(``.corrupt``, for the operator) and starts a fresh schedule, as on a first
start, rather than crash-looping on it.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from rover_link.messages import UavPhase

STATE_VERSION = 1
MAX_STATE_BYTES = 64 * 1024
"""A schedule of at most six UAVs is a few hundred bytes; anything larger is not ours."""


class StateFileError(ValueError):
    """A state file that exists but is not a schedule this daemon wrote."""


@dataclass(frozen=True, slots=True)
class CoordinatorState:
    """Everything the schedule knows that a restart must not forget."""

    uav_ids: tuple[int, ...]
    waiting: tuple[int, ...]
    landed_order: tuple[int, ...]
    on_pad: tuple[int, ...]
    phases: tuple[tuple[int, str], ...]
    engaged: tuple[int, ...]
    cleared_safe_s: float
    seq: int

    def to_json(self) -> str:
        data = asdict(self)
        data["version"] = STATE_VERSION
        data["phases"] = {str(uav): phase for uav, phase in self.phases}
        return json.dumps(data, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> CoordinatorState:
        """Parse and check a snapshot; ValueError (one line) for anything we did not write."""
        try:
            data = json.loads(text)
        except (json.JSONDecodeError, RecursionError) as exc:
            raise ValueError(f"not JSON: {exc}") from None
        if not isinstance(data, dict) or data.get("version") != STATE_VERSION:
            raise ValueError(f"not a version {STATE_VERSION} schedule")
        ids = _ids(data, "uav_ids")
        known = set(ids)
        names = ("waiting", "landed_order", "on_pad", "engaged")
        lists = {name: _ids(data, name) for name in names}
        for name, values in lists.items():
            if not set(values) <= known or len(set(values)) != len(values):
                raise ValueError(f"'{name}' must hold distinct ids of uav_ids {list(ids)}")
        raw_phases = data.get("phases")
        if not isinstance(raw_phases, dict):
            raise ValueError("'phases' must be a table")
        phase_names = {p.value for p in UavPhase}
        phases = []
        for key, value in raw_phases.items():
            if not (key.isdigit() and int(key) in known and value in phase_names):
                raise ValueError(f"'phases' entry {key!r}: {value!r} is not a UAV's phase")
            phases.append((int(key), value))
        clock, seq = data.get("cleared_safe_s"), data.get("seq")
        if isinstance(clock, bool) or not isinstance(clock, int | float) or not 0 <= clock < 1e7:
            raise ValueError("'cleared_safe_s' must be a number of seconds >= 0")
        if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq < 1 << 63:
            raise ValueError("'seq' must be an integer >= 0")
        return cls(
            uav_ids=ids,
            waiting=lists["waiting"],
            landed_order=lists["landed_order"],
            on_pad=lists["on_pad"],
            phases=tuple(sorted(phases)),
            engaged=lists["engaged"],
            cleared_safe_s=float(clock),
            seq=seq,
        )

    def phase_of(self, uav_id: int) -> UavPhase | None:
        return next((UavPhase(p) for u, p in self.phases if u == uav_id), None)


def _ids(data: dict[str, Any], name: str) -> tuple[int, ...]:
    value = data.get(name)
    if not isinstance(value, list) or not all(
        isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 0xFF for v in value
    ):
        raise ValueError(f"'{name}' must be a list of UAV ids in 1..255")
    return tuple(value)


def load_state(path: Path) -> CoordinatorState | None:
    """The schedule saved in ``path``; ``None`` if there is none; StateFileError if unreadable."""
    try:
        with path.open("rb") as handle:
            raw = handle.read(MAX_STATE_BYTES + 1)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise StateFileError(f"{path}: cannot read: {exc.strerror}") from None
    if len(raw) > MAX_STATE_BYTES:
        raise StateFileError(f"{path}: larger than {MAX_STATE_BYTES} bytes")
    try:
        return CoordinatorState.from_json(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise StateFileError(f"{path}: {exc}") from None


def save_state(path: Path, state: CoordinatorState) -> None:
    """Write atomically (temporary file, fsync, rename): a kill mid-write keeps the old file."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as out:
        out.write(state.to_json() + "\n")
        out.flush()
        os.fsync(out.fileno())
    os.replace(tmp, path)


def set_aside(path: Path) -> Path:
    """Keep an unreadable state file for the operator, out of the daemon's way."""
    aside = path.with_name(path.name + ".corrupt")
    os.replace(path, aside)
    return aside
