"""The radio link over a serial telemetry radio (SiK-style), through pyserial.

A serial line is a byte stream with no packet boundaries and occasional
lost or flipped bytes, so each authenticated packet (``radio_framing``, which
also carries the CRC-32 checked before the MAC) is COBS-encoded and put
between two zero bytes: after noise the reader resynchronises at the next
zero instead of losing every packet after it. Any pyserial URL works, which
is how the tests run on ``loop://`` with no hardware.

pyserial is blocking, so reads and writes run in worker threads; the reader
polls with a short timeout so that ``close`` finishes in bounded time.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Self

import serial
from cobs import cobs

from rover_link.link_security import LinkKeys, SecureLink
from rover_link.transports.base import Frame, Transport, TransportError
from rover_link.transports.radio_framing import (
    MAX_FRAMES_PER_PACKET,
    PacketOpener,
    PacketSealer,
    RadioStats,
)
from rover_link.transports.udp_radio import secure_link

log = logging.getLogger(__name__)

DELIMITER = b"\x00"
READ_POLL_S = 0.05
WRITE_TIMEOUT_S = 1.0
MAX_ENCODED_BYTES = 4096
QUEUE_FRAMES = 1024


@dataclass(frozen=True)
class SerialSettings:
    port: str
    baud: int
    keys: LinkKeys
    counter_file: Path | None = None


def stuff(packet: bytes) -> bytes:
    """One packet as it goes on the wire: delimiter, COBS bytes (no zeros), delimiter."""
    return DELIMITER + cobs.encode(packet) + DELIMITER


class PacketSplitter:
    """Cuts a byte stream into packets at the delimiters, undoing the COBS stuffing."""

    def __init__(self, opener: PacketOpener) -> None:
        self._opener = opener
        self._buffer = bytearray()

    def feed(self, chunk: bytes) -> list[Frame]:
        frames: list[Frame] = []
        self._buffer += chunk
        *packets, rest = bytes(self._buffer).split(DELIMITER)
        self._buffer = bytearray(rest)
        if len(self._buffer) > MAX_ENCODED_BYTES:
            # No delimiter for far longer than any packet: noise, start over.
            self._buffer.clear()
            self._opener.stats.corrupted += 1
        for encoded in packets:
            if not encoded:
                continue
            try:
                packet = cobs.decode(encoded)
            except cobs.DecodeError:
                self._opener.stats.received += 1
                self._opener.stats.corrupted += 1
                continue
            frames.extend(self._opener.open(packet) or ())
        return frames


class SerialRadioTransport(Transport):
    """Owns ``port`` from construction on and closes it in ``close``."""

    name = "serial"

    def __init__(self, port: serial.SerialBase, link: SecureLink) -> None:
        self.port = port
        self._opener = PacketOpener(link)
        self._sealer = PacketSealer(link)
        self._splitter = PacketSplitter(self._opener)
        self._frames: asyncio.Queue[Frame] = asyncio.Queue(QUEUE_FRAMES)
        self._write_lock = asyncio.Lock()
        self._closing = False
        self._reader = asyncio.get_running_loop().create_task(
            self._read_loop(), name=f"serial-radio-reader {port.name}"
        )

    @classmethod
    async def open(cls, settings: SerialSettings) -> Self:
        try:
            port = await asyncio.to_thread(
                serial.serial_for_url,
                settings.port,
                baudrate=settings.baud,
                timeout=READ_POLL_S,
                write_timeout=WRITE_TIMEOUT_S,
            )
        except (serial.SerialException, ValueError) as exc:
            raise TransportError(f"serial radio: cannot open {settings.port}: {exc}") from exc
        try:
            link = secure_link(settings.keys, settings.counter_file)
        except TransportError:
            await asyncio.to_thread(port.close)
            raise
        return cls(port, link)

    @property
    def stats(self) -> RadioStats:
        return self._opener.stats

    def _read_available(self) -> bytes:
        return self.port.read(self.port.in_waiting or 1)

    async def _read_loop(self) -> None:
        while not self._closing:
            try:
                chunk = await asyncio.to_thread(self._read_available)
            except serial.SerialException as exc:
                log.error("serial radio: read failed, reader stops: %s", exc)
                return
            for frame in self._splitter.feed(chunk):
                if self._frames.full():
                    self._frames.get_nowait()
                    self.stats.overflowed += 1
                self._frames.put_nowait(frame)

    async def send(self, frame: Frame) -> None:
        await self.send_all([frame])

    async def send_all(self, frames: Sequence[Frame]) -> None:
        if self._closing:
            raise TransportError("serial radio: closed")
        for start in range(0, len(frames), MAX_FRAMES_PER_PACKET):
            wire = stuff(self._sealer.seal(list(frames[start : start + MAX_FRAMES_PER_PACKET])))
            async with self._write_lock:
                try:
                    await asyncio.to_thread(self.port.write, wire)
                except serial.SerialException as exc:
                    self.stats.send_errors += 1
                    raise TransportError(f"serial radio: write failed: {exc}") from exc
            self.stats.sent += 1

    async def recv(self, timeout_s: float) -> Frame | None:
        try:
            async with asyncio.timeout(timeout_s):  # not wait_for: see transports.base
                return await self._frames.get()
        except TimeoutError:
            return None

    async def close(self) -> None:
        if self._closing and not self.port.is_open:
            return
        self._closing = True
        try:
            await asyncio.wait_for(asyncio.shield(self._reader), READ_POLL_S * 20)
        except TimeoutError:
            log.warning("serial radio: reader did not stop in time")
            self._reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._reader
        async with self._write_lock:
            await asyncio.to_thread(self.port.close)
