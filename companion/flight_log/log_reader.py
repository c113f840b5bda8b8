"""Reading a flight log back as typed messages: finished files and files cut short.

Why two paths: a finished MCAP file ends with a summary (chunk indexes) that
lets the ``mcap`` reader seek; a file whose recorder was killed has none,
and ``make_reader`` cannot find its footer. Such a file is scanned from the
start instead, record by record, and the scan stops cleanly at the first
record the crash cut (short read, bad CRC, undecompressable chunk) — every
chunk before it is whole, because the recorder only ever appends whole
chunks (see ``segment_writer``). Either way messages come out in log-time
order (ties in file order), decoded to the dataclasses the pipeline uses.

A rotated log (``NAME_000.mcap``, ``NAME_001.mcap`` …) reads as one log:
give the first segment, or the name the recorder was given.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel as McapChannel
from mcap.records import Message, Metadata
from mcap.records import Schema as McapSchema
from mcap.stream_reader import StreamReader
from mcap.writer import MCAP0_MAGIC

from companion.flight_log import message_codec
from companion.flight_log.config_record import ConfigRecord
from companion.flight_log.frame_codec import decode_frame
from companion.flight_log.segment_writer import METADATA_NAME, segment_path
from companion.flight_log.topics import CONFIG, KIND_TYPES, Channel

# What a crash-cut tail looks like to the mcap stream reader.
_CUT_TAIL = (McapError, struct.error, ValueError, zstandard.ZstdError)
# What a damaged record looks like once read (issue 13: bytes flipped or cut in the middle of
# a file whose summary survived): its payload does not decode. Replay stops there. A length
# field flipped to a huge value makes mcap ask for more bytes than an index holds (OverflowError,
# found by tests/test_fuzz_inputs.py once the flag's record grew its ``window``).
_DAMAGED = (
    *_CUT_TAIL,
    KeyError,
    IndexError,
    TypeError,
    UnicodeDecodeError,
    EOFError,
    OverflowError,
)
_SEGMENT_STEM = re.compile(r"^(?P<base>.*)_(?P<index>\d{3})$")
RawMessage = tuple[McapSchema | None, McapChannel, Message]


class LogReadError(OSError):
    """The log cannot be read at all (missing, not MCAP, nothing written)."""


@dataclass(frozen=True)
class LogMessage:
    """One decoded message with where it was logged."""

    channel: Channel
    log_time_ns: int
    sequence: int
    message: Any

    @property
    def t_s(self) -> float:
        return self.log_time_ns * 1e-9


@dataclass
class Segment:
    path: Path
    indexed: bool  # finished: summary and indexes present
    cut_at: str | None = None  # for a scanned segment, where and why the scan stopped


def log_segments(path: str | Path) -> list[Path]:
    """The files of one log: ``path`` itself, or its ``_000``, ``_001`` … segments in order."""
    path = Path(path)
    first = path
    if not path.exists():
        first = segment_path(path, 0, rotating=True)
        if not first.exists():
            raise LogReadError(f"{path}: no such log (nor {first.name})")
    match = _SEGMENT_STEM.match(first.stem)
    if match is None:
        return [first]
    base = first.with_name(match["base"] + first.suffix)
    index = int(match["index"])
    paths = []
    while (candidate := segment_path(base, index, rotating=True)).exists():
        paths.append(candidate)
        index += 1
    return paths


def _summary_present(path: Path) -> bool:
    with open(path, "rb") as f:
        try:
            return make_reader(f).get_summary() is not None
        except _CUT_TAIL:
            return False


def _decode(channel: Channel, data: bytes) -> Any:
    if channel.kind == "frame":
        return decode_frame(data)
    return message_codec.decode(KIND_TYPES[channel.kind], data)


@dataclass
class FlightLog:
    """An open log (one file or a rotated series). ``messages()`` may be called many times."""

    path: Path
    segments: list[Segment] = field(init=False)
    metadata: dict[str, str] = field(init=False)

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        try:
            paths = log_segments(self.path)
            for p in paths:
                with open(p, "rb") as f:
                    if f.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
                        raise LogReadError(f"{p}: not an MCAP file (or cut before its header)")
            self.segments = [Segment(p, _summary_present(p)) for p in paths]
            self.metadata = self._read_metadata(self.segments[0])
        except LogReadError:
            raise
        except (*_DAMAGED, OSError) as error:
            what = error or type(error).__name__
            raise LogReadError(f"{self.path}: not a readable MCAP file ({what})") from error

    @property
    def complete(self) -> bool:
        """Every segment was finished (closed cleanly) and read whole; False after a crash."""
        return all(s.indexed and s.cut_at is None for s in self.segments)

    @property
    def paths(self) -> list[Path]:
        return [s.path for s in self.segments]

    @staticmethod
    def _read_metadata(segment: Segment) -> dict[str, str]:
        with open(segment.path, "rb") as f:
            try:
                records: Iterator[Any]
                if segment.indexed:
                    records = iter(make_reader(f).iter_metadata())
                else:
                    records = StreamReader(f).records
                for record in records:
                    if isinstance(record, Metadata) and record.name == METADATA_NAME:
                        return dict(record.metadata)
            except _DAMAGED:
                pass
        return {}

    def _scan(self, segment: Segment) -> list[RawMessage]:
        """Every whole message of an unfinished segment, in file order, up to the cut."""
        schemas: dict[int, McapSchema] = {}
        channels: dict[int, McapChannel] = {}
        out: list[RawMessage] = []
        with open(segment.path, "rb") as f:
            try:
                for record in StreamReader(f, validate_crcs=True).records:
                    if isinstance(record, McapSchema):
                        schemas[record.id] = record
                    elif isinstance(record, McapChannel):
                        channels[record.id] = record
                    elif isinstance(record, Message):
                        channel = channels[record.channel_id]
                        out.append((schemas.get(channel.schema_id), channel, record))
            except _DAMAGED as error:
                segment.cut_at = f"byte {f.tell()}: {error or type(error).__name__}"
            else:
                segment.cut_at = "end of file without a summary"
        return out

    def _raw(self, segment: Segment) -> Iterator[RawMessage]:
        if segment.indexed:
            with open(segment.path, "rb") as f:
                yield from make_reader(f).iter_messages(log_time_order=True)
        else:
            # The recorder writes in log-time order; the stable sort only guards that.
            yield from sorted(self._scan(segment), key=lambda m: m[2].log_time)

    def messages(self, kinds: Collection[str] | None = None) -> Iterator[LogMessage]:
        """Decoded messages in log-time order (``kinds``: only these, e.g. {"setpoint"})."""
        wanted = None if kinds is None else set(kinds)
        known: dict[int, Channel | None] = {}
        for segment in self.segments:
            known.clear()  # channel ids are per file
            raw = self._raw(segment)
            while True:
                # A damaged record ends the log there: what came before is replayed, and
                # ``cut_at`` says where it stopped (never a traceback, issue 13).
                try:
                    item = next(raw, None)
                    if item is None:
                        break
                    _, mcap_channel, message = item
                    channel = known.get(mcap_channel.id, ...)
                    if channel is ...:
                        metadata = dict(mcap_channel.metadata)
                        channel = Channel.from_metadata(mcap_channel.topic, metadata)
                        known[mcap_channel.id] = channel
                    if channel is None or (wanted is not None and channel.kind not in wanted):
                        continue
                    decoded = _decode(channel, message.data)
                except _DAMAGED as error:
                    why = " ".join(str(error).split()) or type(error).__name__
                    segment.cut_at = f"a damaged record: {why}"
                    return
                yield LogMessage(channel, message.log_time, message.sequence, decoded)

    def configs(self) -> dict[int, ConfigRecord]:
        """Each UAV's recorded pipeline configuration (the first one logged)."""
        found: dict[int, ConfigRecord] = {}
        for item in self.messages({CONFIG}):
            found.setdefault(item.message.uav_id, item.message)
        return found


def open_log(path: str | Path) -> FlightLog:
    return FlightLog(Path(path))
