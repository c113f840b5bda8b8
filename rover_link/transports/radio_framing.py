"""Secured packets for the radio links (UDP over Wi-Fi and the serial radio), version 2.

A radio is open to anyone in range, so every packet carries proof of origin
and freshness from ``link_security`` (the rover's Ed25519 signature, or a
UAV's MAC, over the frames and the freshness value). One packet carries one
or more CAN-style frames::

    offset  size  field
    0       2     magic b"CL"
    2       1     version (2)
    3       1     sender id (0 = rover, else the UAV id)
    4       2     frames length n, big-endian
    6       n     frames, each: arbitration id (u16 BE), dlc (u8), dlc data bytes
    6+n     2     authentication length m, big-endian
    8+n     m     authentication information (link_security: FV, the rover's list of
                  UAVs heard or a UAV's echo, then the signature or the MAC)
    8+n+m   4     CRC-32 (zlib) over bytes 0 .. 8+n+m-1, big-endian

The CRC is checked first, so line noise (corrupted) and an attacker without
the key (forged) are told apart in the counters. Nothing dropped is ever
passed on; each drop is counted by its reason.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

from rover_link.link_security import MAX_FRAMES, SecureLink, Verdict, frames_bytes, parse_frames
from rover_link.transports.base import Frame

MAGIC = b"CL"
VERSION = 2
HEADER = struct.Struct(">2sBBH")
LENGTH = struct.Struct(">H")
CRC = struct.Struct(">I")
MAC_BYTES = 16
MAX_FRAMES_PER_PACKET = MAX_FRAMES
TRANSPORT = "radio"
MAX_PACKET_BYTES = 2048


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
    stale: int = 0
    role: int = 0
    unknown_sender: int = 0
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
            + self.stale
            + self.role
            + self.unknown_sender
            + self.malformed
            + self.echoes
            + self.overflowed
        )


class PacketSealer:
    """Turns this end's frames into one secured packet."""

    def __init__(self, link: SecureLink) -> None:
        self.link = link

    def seal(self, frames: list[Frame] | tuple[Frame, ...]) -> bytes:
        if len(frames) > MAX_FRAMES_PER_PACKET:
            limit = MAX_FRAMES_PER_PACKET
            raise ValueError(f"{len(frames)} frames; a packet holds at most {limit}")
        blob = frames_bytes(frames)
        auth = self.link.seal(blob)
        body = (
            HEADER.pack(MAGIC, VERSION, self.link.own_id, len(blob))
            + blob
            + LENGTH.pack(len(auth))
            + auth
        )
        return body + CRC.pack(zlib.crc32(body))


class PacketOpener:
    """Checks packets from any sender and passes on only the frames it may act on."""

    def __init__(self, link: SecureLink) -> None:
        self.link = link
        self.stats = RadioStats()

    def open(self, packet: bytes) -> list[Frame] | None:
        """The frames in ``packet``, or ``None`` (and one counter up) if it must be dropped."""
        stats = self.stats
        stats.received += 1
        if len(packet) < HEADER.size + LENGTH.size + CRC.size:
            stats.truncated += 1
            return None
        if len(packet) > MAX_PACKET_BYTES:
            stats.corrupted += 1
            return None
        magic, version, sender, n = HEADER.unpack_from(packet)
        if magic != MAGIC:
            stats.corrupted += 1
            return None
        auth_at = HEADER.size + n
        if len(packet) < auth_at + LENGTH.size + CRC.size:
            stats.truncated += 1
            return None
        (m,) = LENGTH.unpack_from(packet, auth_at)
        end = auth_at + LENGTH.size + m
        if len(packet) < end + CRC.size:
            stats.truncated += 1
            return None
        body, crc = packet[:end], packet[end : end + CRC.size]
        if len(packet) > end + CRC.size or CRC.unpack(crc)[0] != zlib.crc32(body):
            stats.corrupted += 1
            return None
        if version != VERSION:
            stats.unknown_version += 1
            return None
        if sender == self.link.own_id:
            stats.echoes += 1
            return None
        blob, auth = body[HEADER.size : auth_at], body[auth_at + LENGTH.size :]
        verdict = self.link.open(sender, blob, auth)
        if verdict is not Verdict.ACCEPTED:
            setattr(stats, verdict.value, getattr(stats, verdict.value) + 1)  # one per reason
            return None
        frames = parse_frames(blob, MAX_FRAMES_PER_PACKET)
        assert frames is not None  # link.open parsed them already
        stats.accepted += 1
        return frames
