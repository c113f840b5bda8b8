"""The secured link on a CAN bus, the AUTOSAR SecOC way: data frames, then their authenticator.

AUTOSAR SecOC protects a PDU with *authentication information*: a freshness
value and an authenticator (a truncated MAC, or a signature) over the data,
a data id and the full freshness value. Where the PDU has no room for it, as
here (every data frame is a full classic 8-byte frame), SecOC sends it as a
separate cryptographic PDU linked to the authentic one ("secured PDU
collection"). That is what this module does, with ``link_security``'s
authentication information:

* the rover sends its cycle's data frames (flag, queue, engaged UAVs, rover
  state), then ``RoverAuth`` frames at 0x180 carrying FV, the UAVs it heard
  and its Ed25519 signature over those data frames (83 bytes for two UAVs:
  12 frames; 103 for six: 15);
* a UAV sends its status at 0x200 + id, then ``UavAuth`` frames at 0x400 + id
  (FV, echo, a 64-bit truncated HMAC: 3 frames).

Each authenticator frame is ``[index << 4 | (count - 1)] + 7 bytes`` of
``[number of data frames covered] + authentication information``, zero-padded
in the last (the count is SecOC's message link: frames injected before a
cycle are not mixed into it). A receiver keeps, per sender, the data frames
since that sender's last authenticator and releases the covered ones only
when the authenticator that follows verifies; a lost frame, one out of order
or an incomplete authenticator drops the whole cycle (the UAVs then hold: no
flag is a "not cleared"). Nothing unauthenticated is released, so the landing
flag is never taken from CAN without its signature.

CAN FD (64-byte frames) would carry the same information in two frames; the
link uses classic CAN only, which every CAN hat of the Pi speaks. At 10 Hz
with six UAVs the authenticators add ~330 frames/s, under 10 % of a
500 kbit/s bus.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rover_link.link_security import (
    MAX_FRAMES,
    ROVER_FRAME_IDS,
    ROVER_ID,
    SecureLink,
    Verdict,
    frames_bytes,
)
from rover_link.transports.base import MAX_CLASSIC_DLC, Frame

ROVER_AUTH_ID = 0x180
UAV_AUTH_BASE_ID = 0x400
UAV_STATUS_BASE = 0x200
MAX_UAV = 0xFF
CHUNK_BYTES = MAX_CLASSIC_DLC - 1
MAX_CHUNKS = 16
TRANSPORT = "can"
MAC_BYTES = 8


def auth_id_of(sender: int) -> int:
    return ROVER_AUTH_ID if sender == ROVER_ID else UAV_AUTH_BASE_ID + sender


def sender_of(arbitration_id: int) -> tuple[int, bool] | None:
    """(sender, is an authenticator frame) for the link's ids; ``None`` for any other id."""
    if arbitration_id == ROVER_AUTH_ID:
        return ROVER_ID, True
    if arbitration_id in ROVER_FRAME_IDS:
        return ROVER_ID, False
    if UAV_STATUS_BASE < arbitration_id <= UAV_STATUS_BASE + MAX_UAV:
        return arbitration_id - UAV_STATUS_BASE, False
    if UAV_AUTH_BASE_ID < arbitration_id <= UAV_AUTH_BASE_ID + MAX_UAV:
        return arbitration_id - UAV_AUTH_BASE_ID, True
    return None


def authenticator_frames(sender: int, auth: bytes) -> list[Frame]:
    count = -(-len(auth) // CHUNK_BYTES)
    if not 1 <= count <= MAX_CHUNKS:
        raise ValueError(f"{len(auth)} bytes of authentication do not fit {MAX_CHUNKS} frames")
    frames = []
    for index in range(count):
        chunk = auth[index * CHUNK_BYTES : (index + 1) * CHUNK_BYTES].ljust(CHUNK_BYTES, b"\0")
        frames.append(Frame(auth_id_of(sender), bytes([index << 4 | (count - 1)]) + chunk))
    return frames


class SecOcSender:
    """This end's frames with their authenticator appended."""

    def __init__(self, link: SecureLink) -> None:
        self.link = link

    def secure(self, frames: list[Frame]) -> list[Frame]:
        if not 1 <= len(frames) <= MAX_FRAMES:
            raise ValueError(f"{len(frames)} frames; one authenticator covers 1..{MAX_FRAMES}")
        auth = self.link.seal(frames_bytes(frames))
        return [*frames, *authenticator_frames(self.link.own_id, bytes([len(frames)]) + auth)]


@dataclass
class SecOcStats:
    """What a receiver made of the bus, by reason (the radio's RadioStats, for CAN)."""

    frames: int = 0
    accepted: int = 0
    released_frames: int = 0
    not_ours: int = 0
    incomplete: int = 0
    overflowed: int = 0
    forged: int = 0
    replayed: int = 0
    stale: int = 0
    role: int = 0
    unknown_sender: int = 0
    malformed: int = 0


@dataclass
class _Pending:
    frames: list[Frame] = field(default_factory=list)
    chunks: dict[int, bytes] = field(default_factory=dict)
    count: int = 0


class SecOcReceiver:
    """Frames in, in bus order; out only the data frames an authenticator has vouched for."""

    def __init__(self, link: SecureLink) -> None:
        self.link = link
        self.stats = SecOcStats()
        self._pending: dict[int, _Pending] = {}

    def feed(self, frame: Frame) -> list[Frame]:
        self.stats.frames += 1
        origin = sender_of(frame.arbitration_id)
        if origin is None or origin[0] == self.link.own_id or not self.link.hears(origin[0]):
            self.stats.not_ours += 1
            return []
        sender, is_auth = origin
        pending = self._pending.setdefault(sender, _Pending())
        if not is_auth:
            if pending.chunks:  # an authenticator cut short by new data: drop that cycle
                self.stats.incomplete += 1
                pending.frames.clear()
                pending.chunks.clear()
            if len(pending.frames) >= MAX_FRAMES:
                self.stats.overflowed += 1
                pending.frames.clear()
            pending.frames.append(frame)
            return []
        return self._on_chunk(sender, pending, frame.data)

    def _on_chunk(self, sender: int, pending: _Pending, data: bytes) -> list[Frame]:
        if len(data) != MAX_CLASSIC_DLC:
            self.stats.malformed += 1
            return []
        index, count = data[0] >> 4, (data[0] & 0x0F) + 1
        if not pending.frames or index >= count or (pending.chunks and count != pending.count):
            self.stats.incomplete += 1
            pending.frames.clear()
            pending.chunks.clear()
            return []
        pending.count = count
        pending.chunks[index] = data[1:]
        if len(pending.chunks) < count:
            return []
        joined = b"".join(pending.chunks[i] for i in range(count))
        held, pending.frames = pending.frames, []
        pending.chunks.clear()
        covered, auth = joined[0], joined[1:]
        length = self.link.auth_length(sender, auth)
        if not 1 <= covered <= len(held) or length is None or length > len(auth):
            self.stats.malformed += 1
            return []
        if any(auth[length:]):
            self.stats.malformed += 1
            return []
        self.stats.incomplete += len(held) > covered  # frames nobody vouched for: dropped
        frames = held[-covered:]
        verdict = self.link.open(sender, frames_bytes(frames), auth[:length])
        if verdict is not Verdict.ACCEPTED:
            name = verdict.value
            setattr(self.stats, name, getattr(self.stats, name) + 1)
            return []
        self.stats.accepted += 1
        self.stats.released_frames += len(frames)
        return frames
