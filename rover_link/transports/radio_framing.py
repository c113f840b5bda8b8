"""Authenticated packets for the radio links (UDP over Wi-Fi and the serial radio).

A radio is open to anyone in range, so unlike the CAN bus it needs proof of
origin and freshness. One packet carries one or more CAN-style frames::

    offset  size  field
    0       2     magic b"CL"
    2       1     version (1)
    3       1     sender id (0 = rover, else the UAV id)
    4       8     counter, big-endian u64, strictly increasing per sender
    12      2     payload length n, big-endian
    14      n     frames, each: arbitration id (u16 BE), dlc (u8), dlc data bytes
    14+n    16    HMAC-SHA256 over bytes 0 .. 14+n-1 with the pre-shared key, first 16 bytes
    30+n    4     CRC-32 (zlib) over bytes 0 .. 30+n-1, big-endian

The CRC is checked before the MAC so that line noise (corrupted) and an
attacker without the key (forged) are told apart in the counters. The counter
defeats replay: a receiver keeps, per sender, the highest counter seen and a
64-packet window below it (as IPsec does), so a datagram reordered by Wi-Fi
still passes once while a copy never does. Nothing dropped is ever passed on.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import struct
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

from rover_link.transports.base import MAX_CLASSIC_DLC, MAX_STANDARD_ID, Frame

MAGIC = b"CL"
VERSION = 1
HEADER = struct.Struct(">2sBBQH")
FRAME_HEADER = struct.Struct(">HB")
MAC_BYTES = 16
CRC = struct.Struct(">I")
OVERHEAD_BYTES = HEADER.size + MAC_BYTES + CRC.size
MIN_KEY_BYTES = 16
MAX_FRAMES_PER_PACKET = 16
REPLAY_WINDOW = 64
MAX_COUNTER = (1 << 64) - 1


@dataclass
class RadioStats:
    """What a radio receiver saw and what it dropped, by reason."""

    sent: int = 0
    received: int = 0
    accepted: int = 0
    truncated: int = 0
    corrupted: int = 0
    unknown_version: int = 0
    forged: int = 0
    replayed: int = 0
    malformed: int = 0
    echoes: int = 0
    overflowed: int = 0
    send_errors: int = 0

    @property
    def dropped(self) -> int:
        return (
            self.truncated
            + self.corrupted
            + self.unknown_version
            + self.forged
            + self.replayed
            + self.malformed
            + self.echoes
            + self.overflowed
        )


def check_key(key: bytes) -> bytes:
    if len(key) < MIN_KEY_BYTES:
        raise ValueError(f"the radio key must be at least {MIN_KEY_BYTES} bytes, got {len(key)}")
    return key


def _mac(key: bytes, signed: bytes) -> bytes:
    return hmac.new(key, signed, hashlib.sha256).digest()[:MAC_BYTES]


class PacketCounter:
    """Hands out counters that never repeat for this sender, even across restarts.

    Receivers reject any counter not above what they have seen, so a sender
    that restarted at 0 would be deaf-muted until it caught up. Starting from
    the wall clock in microseconds keeps it increasing across reboots; a
    Raspberry Pi has no RTC and may boot with its clock behind, so the optional
    ``state_file`` also remembers a reserved upper bound (written every
    ``block`` packets, not every packet, to spare the SD card).
    """

    def __init__(
        self, start: int | None = None, state_file: Path | None = None, block: int = 1 << 16
    ) -> None:
        value = time.time_ns() // 1000 if start is None else start
        self._state_file = state_file
        self._block = block
        if state_file is not None:
            value = max(value, self._stored(state_file))
        if not 0 <= value < MAX_COUNTER:
            raise ValueError(f"packet counter start {value} outside 0..2^64-2")
        self._next = value
        self._reserved = value
        self._reserve()

    @staticmethod
    def _stored(path: Path) -> int:
        try:
            return int(path.read_text().strip())
        except FileNotFoundError:
            return 0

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


class PacketSealer:
    """Turns frames into one authenticated packet from this sender."""

    def __init__(self, key: bytes, sender_id: int, counter: PacketCounter | None = None) -> None:
        if not 0 <= sender_id <= 0xFF:
            raise ValueError(f"sender id {sender_id} outside 0..255")
        self._key = check_key(key)
        self.sender_id = sender_id
        self._counter = counter if counter is not None else PacketCounter()

    def seal(self, frames: list[Frame] | tuple[Frame, ...]) -> bytes:
        if len(frames) > MAX_FRAMES_PER_PACKET:
            limit = MAX_FRAMES_PER_PACKET
            raise ValueError(f"{len(frames)} frames; a packet holds at most {limit}")
        payload = b"".join(
            FRAME_HEADER.pack(f.arbitration_id, len(f.data)) + f.data for f in frames
        )
        header = HEADER.pack(MAGIC, VERSION, self.sender_id, self._counter.next(), len(payload))
        signed = header + payload
        body = signed + _mac(self._key, signed)
        return body + CRC.pack(zlib.crc32(body))


class ReplayWindow:
    """The counters one sender has used: the highest, and which of the 64 below it."""

    def __init__(self, size: int = REPLAY_WINDOW) -> None:
        self.size = size
        self.highest: int | None = None
        self._seen = 0

    def is_fresh(self, counter: int) -> bool:
        if self.highest is None or counter > self.highest:
            return True
        behind = self.highest - counter
        return behind < self.size and not (self._seen >> behind) & 1

    def mark(self, counter: int) -> None:
        if self.highest is None:
            self.highest, self._seen = counter, 1
        elif counter > self.highest:
            shift = counter - self.highest
            self._seen = ((self._seen << shift) | 1) & ((1 << self.size) - 1)
            self.highest = counter
        else:
            self._seen |= 1 << (self.highest - counter)


def _parse_frames(payload: bytes) -> list[Frame] | None:
    frames: list[Frame] = []
    at = 0
    while at < len(payload):
        if at + FRAME_HEADER.size > len(payload):
            return None
        arbitration_id, dlc = FRAME_HEADER.unpack_from(payload, at)
        at += FRAME_HEADER.size
        if arbitration_id > MAX_STANDARD_ID or dlc > MAX_CLASSIC_DLC or at + dlc > len(payload):
            return None
        frames.append(Frame(arbitration_id, payload[at : at + dlc]))
        at += dlc
    if len(frames) > MAX_FRAMES_PER_PACKET:
        return None
    return frames


class PacketOpener:
    """Checks packets from any sender and passes on only the frames of genuine, fresh ones.

    ``own_sender_id`` drops our own packets coming back (a Wi-Fi broadcast is
    heard by its sender, a half-duplex radio may echo), counted as echoes.
    """

    def __init__(self, key: bytes, own_sender_id: int | None = None) -> None:
        self._key = check_key(key)
        self._own = own_sender_id
        self._windows: dict[int, ReplayWindow] = {}
        self.stats = RadioStats()

    def open(self, packet: bytes) -> list[Frame] | None:
        """The frames in ``packet``, or ``None`` (and one counter up) if it must be dropped."""
        stats = self.stats
        stats.received += 1
        if len(packet) < OVERHEAD_BYTES:
            stats.truncated += 1
            return None
        magic, version, sender, counter, length = HEADER.unpack_from(packet)
        if magic != MAGIC:
            stats.corrupted += 1
            return None
        expected = OVERHEAD_BYTES + length
        if len(packet) < expected:
            stats.truncated += 1
            return None
        body, crc = packet[: expected - CRC.size], packet[expected - CRC.size :]
        if len(packet) > expected or CRC.unpack(crc)[0] != zlib.crc32(body):
            stats.corrupted += 1
            return None
        if version != VERSION:
            stats.unknown_version += 1
            return None
        signed, mac = body[:-MAC_BYTES], body[-MAC_BYTES:]
        if not hmac.compare_digest(mac, _mac(self._key, signed)):
            stats.forged += 1
            return None
        if sender == self._own:
            stats.echoes += 1
            return None
        window = self._windows.setdefault(sender, ReplayWindow())
        if not window.is_fresh(counter):
            stats.replayed += 1
            return None
        window.mark(counter)
        frames = _parse_frames(signed[HEADER.size :])
        if frames is None:
            stats.malformed += 1
            return None
        stats.accepted += 1
        return frames
