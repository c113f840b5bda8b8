"""An MCAP file that is complete at every instant: what a SIGKILL leaves, any reader opens.

Why: a finished MCAP file ends with ``DataEnd``, the summary, a ``Footer``
and the magic bytes; a seeking reader (``mcap.reader.make_reader`` on a
file, Foxglove) reads the footer first. A recorder killed mid-flight never
writes it, so the standard reader refuses the file ("expected footer at end
of MCAP file") and only a hand-written scan got through. This file object
sits between ``mcap.writer.Writer`` and the disk and keeps, after every
system call it makes, a file that ends in a valid tail:

    … records … [DataEnd][Footer: no summary][magic]

A footer without a summary tells the standard reader to read the records
from the start, which stops cleanly at that ``DataEnd``/``Footer``.
Appending the bytes of one commit (a chunk and its message indexes, handed
over by ``Writer.flush()``) takes three writes, each leaving a valid file:

1. the next tail, past the end of the file (a hole opens before it; no
   reader gets there: the old tail still ends the records it reads);
2. the new records, into the hole;
3. the switch: the old tail's first 9 bytes (the ``DataEnd`` record's
   header) become the header of a private record (opcode ``PAD_OPCODE``,
   which every MCAP reader skips) that covers the old tail, so a reader now
   steps over it into the new records and stops at the new tail.

Writes 1 and 3 are under 64 bytes and never cross a 4 KiB page, so a kill
cannot leave them half done (Linux copies a write into the page cache page
by page and checks for a fatal signal only between pages); write 2 may be
cut anywhere, unseen. ``finish()`` lays the real summary down the same way
and then truncates the temporary tail after it. Each commit costs 50 bytes
of skipped tail.

What this does not cover: a power cut loses what the OS had not written
back (``fsync`` bounds that, see ``segment_writer``), and may leave such a
file torn; the project's reader (``log_reader``) scans those up to the tear.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable
from pathlib import Path

from mcap.opcode import Opcode
from mcap.writer import MCAP0_MAGIC

PAGE = 4096
PAD_OPCODE = 0x80  # MCAP reserves 0x80–0xFF for private records: readers skip them
RECORD_HEADER = 9  # opcode (1) + length (8)


def _record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


TAIL = (
    _record(Opcode.DATA_END, struct.pack("<I", 0))
    + _record(Opcode.FOOTER, struct.pack("<QQI", 0, 0, 0))
    + MCAP0_MAGIC
)
"""DataEnd (no data CRC) + Footer (no summary) + magic: the end of a file with no summary."""


def pad_header(total_bytes: int) -> bytes:
    """The header of a private record ``total_bytes`` long (header included)."""
    return struct.pack("<BQ", PAD_OPCODE, total_bytes - RECORD_HEADER)


def _pad_to_page(end: int) -> bytes:
    """A private record that moves ``end`` so that a tail after it fits in one page."""
    room = PAGE - end % PAGE
    if room >= len(TAIL):
        return b""
    size = room if room >= RECORD_HEADER else room + PAGE
    return pad_header(size) + bytes(size - RECORD_HEADER)


Pwrite = Callable[[int, bytes, int], int]


class AtomicTailFile:
    """A write-only file for ``mcap.writer.Writer``; bytes reach the disk at ``commit()``.

    ``pwrite`` and ``truncate`` are ``os.pwrite`` and ``os.ftruncate``; a test
    passes recording ones to replay a kill between any two of them.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        pwrite: Pwrite = os.pwrite,
        truncate: Callable[[int, int], None] = os.ftruncate,
    ) -> None:
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pwrite = pwrite
        self._truncate = truncate
        self._pending = bytearray()
        self._tail_at: int | None = None  # where the current tail starts (None: nothing yet)

    # The file-object surface the mcap writer uses.
    def write(self, data: bytes) -> int:
        self._pending += data
        return len(data)

    def tell(self) -> int:
        """Where the next byte given to ``write`` will lie in the file (the writer's offsets)."""
        return self._base() + len(self._pending)

    def flush(self) -> None:
        """Nothing: bytes are placed by ``commit()``, whole records at a time."""

    @property
    def size(self) -> int:
        """The file's length once everything committed is written."""
        return 0 if self._tail_at is None else self._tail_at + len(TAIL)

    def _base(self) -> int:
        return self.size

    def _write_all(self, data: bytes, at: int) -> None:
        view = memoryview(data)
        while view:
            written = self._pwrite(self.fd, view, at)
            view, at = view[written:], at + written

    def _lay_down(self, data: bytes, tail_at: int) -> None:
        """Steps 1–3 of the module docstring: the next tail at ``tail_at``, then ``data``."""
        self._write_all(TAIL, tail_at)
        self._write_all(data, self._base())
        if self._tail_at is not None:
            self._write_all(pad_header(len(TAIL)), self._tail_at)

    def commit(self) -> None:
        """Put what the writer gave since the last commit on disk, keeping the file complete."""
        if not self._pending:
            return
        data = bytes(self._pending)
        data += _pad_to_page(self._base() + len(data))  # the records run on into the tail
        self._pending.clear()
        tail_at = self._base() + len(data)
        self._lay_down(data, tail_at)
        self._tail_at = tail_at

    def finish(self) -> None:
        """Commit the writer's ``finish()`` output (summary, real footer) and drop the old tail."""
        data = bytes(self._pending)
        self._pending.clear()
        end = self._base() + len(data)
        # A temporary tail past the real footer (in one page: a hole may open before it) …
        temporary = end if end % PAGE + len(TAIL) <= PAGE else (end // PAGE + 1) * PAGE
        self._lay_down(data, temporary)
        self._truncate(self.fd, end)  # … cut off: the file ends with the summary's footer
        self._tail_at = None

    def fileno(self) -> int:
        return self.fd

    def close(self) -> None:
        os.close(self.fd)
