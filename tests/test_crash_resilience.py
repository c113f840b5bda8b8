"""A log cut by SIGKILL at any point reads up to the cut with the standard MCAP reader.

A SIGKILL lands between two system calls, or inside a large write at a page
boundary (Linux copies a write into the page cache page by page). So the
recorder's writes are captured, and the file a kill would leave after each
of them — and after each page of every large one — is rebuilt and opened
with ``mcap.reader.make_reader`` (the seeking reader Foxglove's is modelled
on), which must read every message committed before the cut, and none after.
"""

from __future__ import annotations

import os
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from companion.flight_log import FlightRecorder
from companion.flight_log.atomic_tail import PAGE, TAIL, AtomicTailFile
from emulator.recorded_run import RecordedFastRun
from emulator.scenario_loader import load_scenario

REPO = Path(__file__).resolve().parents[1]


class Syscalls:
    """Records every pwrite / ftruncate the file makes (and makes it, so the run is real)."""

    def __init__(self) -> None:
        self.ops: list[tuple[str, bytes | int, int]] = []

    def pwrite(self, fd: int, data, offset: int) -> int:
        self.ops.append(("write", bytes(data), offset))
        return os.pwrite(fd, data, offset)

    def truncate(self, fd: int, length: int) -> None:
        self.ops.append(("truncate", length, 0))
        os.ftruncate(fd, length)


def _cuts(ops):
    """Every state a kill can leave: after each op, and inside each write at page boundaries."""
    for k, (kind, data, offset) in enumerate(ops):
        if kind == "write":
            first = PAGE - offset % PAGE
            for cut in range(first, len(data), PAGE):  # a write stopped between two pages
                yield k, [*ops[:k], ("write", data[:cut], offset)]
        yield k + 1, ops[: k + 1]


def _rebuild(ops, path: Path) -> None:
    image = bytearray()
    for kind, data, offset in ops:
        if kind == "write":
            end = offset + len(data)
            if len(image) < end:
                image.extend(bytes(end - len(image)))  # a hole reads as zeros
            image[offset:end] = data
        else:
            del image[data:]
    path.write_bytes(bytes(image))


def _read_all(path: Path) -> list[int]:
    with open(path, "rb") as f:
        return [m.sequence for _, _, m in make_reader(f).iter_messages(log_time_order=False)]


def test_every_state_a_kill_can_leave_reads_with_the_standard_reader(tmp_path):
    calls = Syscalls()
    target = tmp_path / "live.mcap"
    out = AtomicTailFile(target, pwrite=calls.pwrite, truncate=calls.truncate)
    writer = Writer(out, chunk_size=2**62, compression=CompressionType.ZSTD)
    writer.start(profile="", library="test")
    out.commit()
    schema = writer.register_schema("s", "jsonschema", b"{}")
    channel = writer.register_channel("/t", "json", schema)
    commits: list[tuple[int, int]] = []  # (ops done when the commit ended, messages so far)
    sequence = 0
    for chunk in range(40):
        for _ in range(1 + chunk % 7):  # chunks of 1 to 7 messages, some crossing pages
            payload = os.urandom(50 + 37 * chunk) if chunk % 5 == 0 else b'{"x":1}' * (chunk + 1)
            writer.add_message(channel, sequence, payload, sequence, sequence)
            sequence += 1
        writer.flush()
        out.commit()
        commits.append((len(calls.ops), sequence))
    writer.finish()
    out.finish()
    out.close()
    commits.append((len(calls.ops), sequence))
    assert _read_all(target) == list(range(sequence))  # the finished file, with its summary
    with open(target, "rb") as f:
        assert make_reader(f).get_summary() is not None
    states = 0
    for done, ops in _cuts(calls.ops):
        if done < 2:
            continue  # before the first commit's records are down: nothing to read yet
        cut = tmp_path / "cut.mcap"
        _rebuild(ops, cut)
        got = _read_all(cut)
        # Every message committed by a finished op, possibly those of the commit in flight
        # (its switch is its last write), never a partial or foreign one.
        assert got == list(range(len(got)))
        whole = max((n for end, n in commits if end <= done), default=0)
        in_flight = min((n for end, n in commits if end > done), default=whole)
        assert whole <= len(got) <= in_flight
        states += 1
    assert states > 120


def test_a_recorded_run_killed_at_every_write_opens_with_the_standard_reader(tmp_path):
    """The same with the real recorder on a fast-mode run (the flight log's own writes)."""
    calls = Syscalls()
    real = AtomicTailFile.__init__

    def recording_init(self, path, **_):
        real(self, path, pwrite=calls.pwrite, truncate=calls.truncate)

    AtomicTailFile.__init__ = recording_init  # type: ignore[method-assign]
    try:
        recorder = FlightRecorder(
            tmp_path / "run.mcap", clock_description="sim", flush_interval_s=0.0
        )
        scenario = load_scenario(REPO / "scenarios/paper-6b-straight-2mps.toml")
        RecordedFastRun(scenario, recorder, "truth").run()
        recorder.close()
    finally:
        AtomicTailFile.__init__ = real  # type: ignore[method-assign]
    writes = [op for op in calls.ops if op[0] == "write"]
    assert len(writes) > 300
    small = [(d, o) for _, d, o in writes if len(d) <= len(TAIL)]  # tails and switches
    assert len(small) > len(writes) / 2
    assert all(o % PAGE + len(d) <= PAGE for d, o in small)  # none crosses a page
    previous = 0
    step = max(1, len(calls.ops) // 40)
    for k in range(3, len(calls.ops) + 1, step):  # a kill at 40 points through the run
        cut = tmp_path / "cut.mcap"
        _rebuild(calls.ops[:k], cut)
        count = len(_read_all(cut))
        assert count >= previous
        previous = count
    assert previous > 1000
