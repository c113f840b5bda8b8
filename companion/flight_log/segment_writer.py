"""The disk side of the flight recorder: MCAP segments that survive a crash and a full disk.

Why it is careful:

* **SIGKILL / crash.** The MCAP summary (indexes) is written only by
  ``finish()``, so a killed process leaves a file without one; the reader
  then scans it (``log_reader``). What it can scan is what reached the
  kernel: this writer finishes the open chunk and hands it to the OS at
  every group boundary (a control cycle) once ``flush_interval_s`` of wall
  time has passed or ``chunk_size`` bytes are waiting. A SIGKILL therefore
  loses at most the last ``flush_interval_s`` (plus one cycle). Chunks end
  only at boundaries, so a cycle is in the file whole or not at all, which
  is what lets replay trust "no setpoint in this cycle".
* **Power loss.** Data handed to the OS survives a killed process but not a
  power cut; ``os.fsync`` every ``fsync_interval_s`` (and at every segment
  end) bounds that loss too. It is not done at every flush because an fsync
  on a Raspberry Pi's SD card can stall for tens of milliseconds, longer
  than a control period. ``fsync_interval_s=None`` leaves it to the OS.
* **Full disk, unwritable folder.** Recording is a passenger, never the
  pilot: any OS error logs one clear error and turns this writer into a
  no-op; it never raises into the flight.
* **Long services.** With ``max_bytes`` the log is a series of segments
  ``NAME_000.mcap``, ``NAME_001.mcap``, …; a new one starts at the first
  boundary at which the file plus what waits to be written (counted
  uncompressed, so the estimate is high) reaches ``max_bytes``: a segment
  stays under ``max_bytes`` but for its summary. Every segment is a
  complete, self-describing MCAP file: the caller re-writes what each must
  hold (the configs) when ``boundary()`` reports a new segment.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path

from mcap.writer import CompressionType, Writer

from companion.flight_log.atomic_tail import AtomicTailFile
from companion.flight_log.topics import Channel
from companion.flight_log.wire_schema import WireSchema

logger = logging.getLogger(__name__)

METADATA_NAME = "coopland.flight_log"
LIBRARY = "coopland flight_log"
_NEVER = 2**62  # the mcap writer's own chunk-size trigger: chunks end only at our boundaries


def segment_path(path: Path, index: int, rotating: bool) -> Path:
    """``path`` itself without rotation; ``stem_000.suffix``, ``stem_001.suffix`` … with it."""
    if not rotating:
        return path
    return path.with_name(f"{path.stem}_{index:03d}{path.suffix}")


class SegmentWriter:
    def __init__(
        self,
        path: str | Path,
        *,
        metadata: Mapping[str, str],
        chunk_size: int,
        max_bytes: int | None,
        flush_interval_s: float,
        fsync_interval_s: float | None,
        wall_clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.base_path = Path(path)
        self.paths: list[Path] = []
        self.failed = False
        self._metadata = dict(metadata)
        self._chunk_size = chunk_size
        self._max_bytes = max_bytes
        self._flush_interval_s = flush_interval_s
        self._fsync_interval_s = fsync_interval_s
        self._wall_clock = wall_clock
        self._file: AtomicTailFile | None = None
        self._mcap: Writer | None = None
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._pending_bytes = 0
        self._last_flush_s = wall_clock()
        self._last_fsync_s = self._last_flush_s
        self._closed = False
        self._guard("open", self._open_segment)

    @property
    def recording(self) -> bool:
        return not self.failed and not self._closed

    def _guard(self, action: str, step: Callable[[], None]) -> bool:
        """Run ``step``; on an OS error log it once and stop recording. True if it worked."""
        try:
            step()
        except (OSError, ValueError) as error:
            where = self.paths[-1] if self.paths else self.base_path
            self.failed = True  # first: the error below may itself be routed into a log
            logger.error(
                "flight log disabled: could not %s %s (%s); the flight continues without a log",
                action,
                where,
                error,
            )
            self._abandon()
            return False
        return True

    def _abandon(self) -> None:
        """Drop the file without writing more (closing may fail again on a full disk)."""
        self._mcap = None
        if self._file is not None:
            with contextlib.suppress(OSError):
                self._file.close()
            self._file = None

    def _open_segment(self) -> None:
        path = segment_path(self.base_path, len(self.paths), self._max_bytes is not None)
        self.paths.append(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self._file = AtomicTailFile(path)  # complete after every write: see atomic_tail
        self._mcap = Writer(
            self._file,  # type: ignore[arg-type]  # a file object as the writer uses one
            chunk_size=_NEVER,
            compression=CompressionType.ZSTD,
        )
        self._mcap.start(profile="", library=LIBRARY)
        self._mcap.add_metadata(
            METADATA_NAME, {**self._metadata, "segment": str(len(self.paths) - 1)}
        )
        self._schema_ids.clear()
        self._channel_ids.clear()
        self._flush(fsync=True)  # the header and the clock are on disk before the first message

    def _channel_id(self, channel: Channel, schema: WireSchema) -> int:
        assert self._mcap is not None
        channel_id = self._channel_ids.get(channel.topic)
        if channel_id is None:
            schema_id = self._schema_ids.get(schema.name)
            if schema_id is None:
                schema_id = self._mcap.register_schema(schema.name, schema.encoding, schema.data)
                self._schema_ids[schema.name] = schema_id
            channel_id = self._mcap.register_channel(
                channel.topic, schema.message_encoding, schema_id, channel.metadata
            )
            self._channel_ids[channel.topic] = channel_id
        return channel_id

    def write(
        self,
        channel: Channel,
        schema: WireSchema,
        payload: bytes,
        log_time_ns: int,
        sequence: int,
    ) -> None:
        """Buffer one message; it reaches the disk at the next due ``boundary()``."""
        if not self.recording:
            return

        def add() -> None:
            assert self._mcap is not None
            channel_id = self._channel_id(channel, schema)
            self._mcap.add_message(channel_id, log_time_ns, payload, log_time_ns, sequence)
            self._pending_bytes += len(payload)

        self._guard("write to", add)

    def _flush(self, fsync: bool) -> None:
        assert self._mcap is not None and self._file is not None
        self._mcap.flush()  # ends the chunk …
        self._file.commit()  # … and hands it to the OS, the file complete at every step
        self._pending_bytes = 0
        now = self._wall_clock()
        self._last_flush_s = now
        due = self._fsync_interval_s is not None and now - self._last_fsync_s >= (
            self._fsync_interval_s
        )
        if fsync or due:
            os.fsync(self._file.fileno())
            self._last_fsync_s = now

    def _finish_segment(self) -> None:
        assert self._mcap is not None and self._file is not None
        self._mcap.finish()
        self._file.finish()
        os.fsync(self._file.fileno())
        self._file.close()
        self._file = None
        self._mcap = None

    def _rotation_due(self) -> bool:
        if self._max_bytes is None or self._file is None:
            return False
        return self._file.tell() + self._pending_bytes >= self._max_bytes

    def boundary(self) -> bool:
        """End of a group of messages (a cycle): flush if due, rotate if due.

        Returns True when a new segment was begun, so the caller re-writes what
        every segment must hold.
        """
        if not self.recording:
            return False
        if self._rotation_due():
            if self._guard("finish", self._finish_segment):
                return self._guard("open", self._open_segment)
            return False
        elapsed = self._wall_clock() - self._last_flush_s
        if self._pending_bytes >= self._chunk_size or (
            self._pending_bytes > 0 and elapsed >= self._flush_interval_s
        ):
            self._guard("write to", lambda: self._flush(fsync=False))
        return False

    def close(self) -> None:
        """Finish the last segment (summary, indexes, fsync). Safe to call twice."""
        if self.recording:
            self._guard("finish", self._finish_segment)
        self._closed = True
