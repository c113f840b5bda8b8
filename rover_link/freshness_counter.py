"""Freshness values that never repeat for one sender, even across restarts and reboots.

Receivers refuse any FV that is not above what they have seen (the replay
window of ``link_security``), so a sender that restarted at 0 would be deaf
until it caught up. Starting from the wall clock in microseconds keeps FVs
rising across reboots; a Raspberry Pi has no RTC and may boot with its clock
behind, so the optional ``state_file`` also remembers a reserved upper bound
(written every ``block`` values, not every one, to spare the SD card).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

MAX_COUNTER = (1 << 64) - 1
MAX_FILE_BYTES = 64


class CounterFileError(ValueError):
    """A counter file that exists but does not hold a counter (one line, naming the file)."""


def read_counter_file(path: Path) -> int:
    """The reserved bound in ``path``; 0 if there is none; CounterFileError if unreadable."""
    try:
        with path.open("rb") as handle:
            raw = handle.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        return 0
    except OSError as exc:
        raise CounterFileError(f"{path}: cannot read the counter file: {exc.strerror}") from None
    text = raw.decode("ascii", errors="replace").strip()
    if len(raw) > MAX_FILE_BYTES or not text.isdigit() or int(text) >= MAX_COUNTER:
        raise CounterFileError(
            f"{path}: not a counter file (one decimal number); remove it to start from the clock"
        )
    return int(text)


class PacketCounter:
    """Hands out FVs in increasing order; see the module docstring."""

    def __init__(
        self, start: int | None = None, state_file: Path | None = None, block: int = 1 << 16
    ) -> None:
        value = time.time_ns() // 1000 if start is None else start
        self._state_file = state_file
        self._block = block
        if state_file is not None:
            value = max(value, read_counter_file(state_file))
        if not 0 <= value < MAX_COUNTER:
            raise ValueError(f"packet counter start {value} outside 0..2^64-2")
        self._next = value
        self._reserved = value
        self._reserve()

    def _reserve(self) -> None:
        if self._state_file is None:
            self._reserved = MAX_COUNTER
            return
        self._reserved = min(self._next + self._block, MAX_COUNTER)
        tmp = self._state_file.with_name(self._state_file.name + ".tmp")
        with tmp.open("w") as out:
            out.write(f"{self._reserved}\n")
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, self._state_file)

    def next(self) -> int:
        if self._next >= MAX_COUNTER:
            raise OverflowError("packet counter exhausted")
        if self._next >= self._reserved:
            self._reserve()
        value = self._next
        self._next += 1
        return value
