"""Who may say what on the rover link, and that it is fresh (issue 13): the secured link, v2.

Roles. Only the rover speaks for the rover: its frames (flag, queue, engaged
UAVs, rover state) carry an **Ed25519 signature** made with the rover's
private key, and every UAV holds only the rover's *public* key. So a UAV's
files, stolen or misused, cannot forge a rover flag — not to the other UAVs
and not to that UAV itself. A UAV speaks only for itself: its status carries
an HMAC-SHA-256 under a key it shares with the rover alone (one key per UAV,
``uav-<id>.key``), and a receiver drops any packet whose frames are not the
sender's own (the rover's ids from sender 0, ``0x200 + id`` from UAV ``id``).
A symmetric key for the rover's broadcast would have been smaller, but anyone
who can verify a MAC can make one: every UAV could then forge flags.

Freshness. Every sealed unit carries the sender's freshness value (FV, a
64-bit counter that never repeats, even across restarts: ``PacketCounter``),
and a receiver keeps a replay window per sender (IPsec-style, 64 wide). That
holds while the receiver runs; for restarts each side also proves it has
heard the other *in this run*:

* the rover lists, in what it signs, each UAV and the newest FV it heard from
  it; a UAV accepts a rover packet only if its own entry is an FV it sent
  since it started. Anything recorded before the UAV restarted lists an older
  FV and is refused.
* a UAV echoes the newest rover FV it heard; the rover accepts a status only
  if the echo is an FV the rover sent since it started.

A sender that restarts keeps its FV rising, so nothing it sent before can
pass the receiver's window. What a receiver learns from a packet it may not
act on (the newest authentic FV) only helps the other side catch up, and an
old packet cannot raise it. Start-up costs one exchange (a status, then a
flag): a UAV that just started holds until the rover has heard it.

A one-way receiver (the emulator's rover-state feed, which the daemon never
answers) cannot run this exchange and checks signature and window only.

``seal`` / ``open`` work on the frames' bytes and return the authentication
information; the radio packet and the CAN SecOC frames only lay them out.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from cryptography.hazmat.primitives.kdf.hkdf import HKDF

from rover_link.codec import (
    FLAG_PART_IDS,
    LANDING_WINDOW_ID,
    MAX_QUEUE_IDS,
    ROVER_PARTS,
    UAV_STATUS_BASE_ID,
)
from rover_link.transports.base import MAX_CLASSIC_DLC, MAX_STANDARD_ID, Frame

ROVER_ID = 0
DOMAIN = b"coopland link v2"
SIGNATURE_BYTES = 64
FV = struct.Struct(">Q")
LISTED = struct.Struct(">BI")
ECHO = struct.Struct(">I")
LOW_BITS = 32
LOW_MASK = (1 << LOW_BITS) - 1
NO_ECHO = 0
REPLAY_WINDOW = 64
MAX_LISTED = MAX_QUEUE_IDS
FRAME_HEADER = struct.Struct(">HB")
ROVER_FRAME_IDS = frozenset((*FLAG_PART_IDS, LANDING_WINDOW_ID, *ROVER_PARTS.values()))
MAX_FRAMES = 16


class FreshnessCounter(Protocol):
    """Hands out FVs that never repeat (``PacketCounter``; tests and fast mode their own)."""

    def next(self) -> int: ...


def frame_ids_of(sender: int) -> frozenset[int]:
    """The CAN ids a sender may use: the rover its own messages, a UAV its status only."""
    if sender == ROVER_ID:
        return ROVER_FRAME_IDS
    return frozenset((UAV_STATUS_BASE_ID + sender,))


def frames_bytes(frames: Sequence[Frame]) -> bytes:
    """Frames as the signature covers them (and the radio packet carries them)."""
    return b"".join(FRAME_HEADER.pack(f.arbitration_id, len(f.data)) + f.data for f in frames)


def parse_frames(blob: bytes, limit: int) -> list[Frame] | None:
    """``frames_bytes`` back into frames; ``None`` if malformed or more than ``limit``."""
    frames: list[Frame] = []
    at = 0
    while at < len(blob):
        if at + FRAME_HEADER.size > len(blob) or len(frames) >= limit:
            return None
        arbitration_id, dlc = FRAME_HEADER.unpack_from(blob, at)
        at += FRAME_HEADER.size
        if arbitration_id > MAX_STANDARD_ID or dlc > MAX_CLASSIC_DLC or at + dlc > len(blob):
            return None
        frames.append(Frame(arbitration_id, blob[at : at + dlc]))
        at += dlc
    return frames


def uav_mac_key(pairwise_key: bytes, uav_id: int, transport: str) -> bytes:
    """The key a UAV's status is MACed with, one per UAV and transport (HKDF, RFC 5869)."""
    info = b"%s uav %d to rover over %s" % (DOMAIN, uav_id, transport.encode())
    return HKDF(algorithm=hashes.SHA256(), length=32, salt=None, info=info).derive(pairwise_key)


def reconstruct(low: int, reference: int) -> int:
    """The largest value <= ``reference`` whose low 32 bits are ``low`` (SecOC FV rebuild)."""
    value = (reference & ~LOW_MASK) | low
    return value - (1 << LOW_BITS) if value > reference else value


class Verdict(enum.Enum):
    ACCEPTED = "accepted"
    FORGED = "forged"  # no valid signature or MAC: not from who it says
    REPLAYED = "replayed"  # authentic, but its FV was seen or is too old
    STALE = "stale"  # authentic and new, but not proof it was made in this run of ours
    ROLE = "role"  # authentic, but frames its sender may not send
    UNKNOWN_SENDER = "unknown_sender"  # nobody we hold a key for
    MALFORMED = "malformed"


@dataclass
class LinkKeys:
    """What one end holds. The rover: its signing key and each UAV's key. A UAV: its own
    key and the rover's public key(s). Two of a kind during a key rotation (both accepted)."""

    own_id: int
    signing_key: Ed25519PrivateKey | None = None
    rover_public_keys: tuple[Ed25519PublicKey, ...] = ()
    uav_keys: dict[int, tuple[bytes, ...]] = field(default_factory=dict)


class ReplayWindow:
    """The FVs one sender has used: the highest, and which of the 64 below it (as IPsec)."""

    def __init__(self, size: int = REPLAY_WINDOW) -> None:
        self.size = size
        self.highest: int | None = None
        self._seen = 0

    def is_fresh(self, fv: int) -> bool:
        if self.highest is None or fv > self.highest:
            return True
        behind = self.highest - fv
        return behind < self.size and not (self._seen >> behind) & 1

    def mark(self, fv: int) -> None:
        if self.highest is None:
            self.highest, self._seen = fv, 1
        elif fv > self.highest:
            shift = fv - self.highest
            self._seen = ((self._seen << shift) | 1) & ((1 << self.size) - 1)
            self.highest = fv
        else:
            self._seen |= 1 << (self.highest - fv)


class SignatureCache:
    """Verified (message digest, signature) pairs: in fast mode every UAV checks the same
    broadcast, and checking one twice proves nothing new. Bounded to the newest few."""

    def __init__(self, size: int = 8) -> None:
        self.size = size
        self._verified: list[bytes] = []

    def verify(self, keys: Iterable[Ed25519PublicKey], signature: bytes, message: bytes) -> bool:
        tag = hashlib.sha256(signature + message).digest()
        if tag in self._verified:
            return True
        for key in keys:
            try:
                key.verify(signature, message)
            except InvalidSignature:
                continue
            self._verified = [*self._verified[-(self.size - 1) :], tag]
            return True
        return False


@dataclass
class _Peer:
    window: ReplayWindow = field(default_factory=ReplayWindow)
    newest_fv: int | None = None
    """The newest authentic FV heard from this peer, acted on or not (listed / echoed back)."""


class SecureLink:
    """One end of the secured link: seals what it sends, opens what it hears.

    ``counter`` hands out this end's FVs (``next()``; it must never repeat, see
    ``PacketCounter``); ``transport`` ("radio", "can") separates the MAC keys
    and messages so nothing sealed for one transport opens on the other;
    ``mac_bytes`` is the UAV MAC's length (16 on the radio, 8 on CAN).
    """

    def __init__(
        self,
        keys: LinkKeys,
        counter: FreshnessCounter,
        transport: str,
        mac_bytes: int,
        *,
        one_way: bool = False,
        signatures: SignatureCache | None = None,
    ) -> None:
        if keys.own_id == ROVER_ID and keys.signing_key is None:
            raise ValueError("the rover's end needs its signing key")
        self.keys = keys
        self.own_id = keys.own_id
        self.transport = transport.encode()
        self.mac_bytes = mac_bytes
        self.one_way = one_way
        self._counter = counter
        self._first_fv: int | None = None
        self._last_fv: int | None = None
        self._peers: dict[int, _Peer] = {}
        self._signatures = signatures if signatures is not None else SignatureCache()
        self._mac_keys = {
            uav: tuple(uav_mac_key(k, uav, transport) for k in ks)
            for uav, ks in keys.uav_keys.items()
        }

    # -- sending --------------------------------------------------------------------------------

    def _next_fv(self) -> int:
        fv = self._counter.next()
        if self._first_fv is None:
            self._first_fv = fv
        self._last_fv = fv
        return fv

    def seal(self, blob: bytes) -> bytes:
        """The authentication information for ``blob`` (this end's frames, ``frames_bytes``)."""
        fv = self._next_fv()
        if self.own_id == ROVER_ID:
            listed = sorted(
                (uav, peer.newest_fv & LOW_MASK)
                for uav, peer in self._peers.items()
                if peer.newest_fv is not None and uav in self.keys.uav_keys
            )[:MAX_LISTED]
            head = FV.pack(fv) + bytes([len(listed)]) + b"".join(LISTED.pack(*e) for e in listed)
            assert self.keys.signing_key is not None
            return head + self.keys.signing_key.sign(self._message(ROVER_ID, blob, head))
        rover = self._peers.get(ROVER_ID)
        echo = NO_ECHO if rover is None or rover.newest_fv is None else rover.newest_fv & LOW_MASK
        head = FV.pack(fv) + ECHO.pack(echo)
        key = self._mac_keys[self.own_id][0]
        return head + self._mac(key, self.own_id, blob, head)

    def _message(self, sender: int, blob: bytes, head: bytes) -> bytes:
        return b"%s|%s|%d|" % (DOMAIN, self.transport, sender) + head + blob

    def _mac(self, key: bytes, sender: int, blob: bytes, head: bytes) -> bytes:
        digest = hmac.new(key, self._message(sender, blob, head), hashlib.sha256).digest()
        return digest[: self.mac_bytes]

    # -- receiving ------------------------------------------------------------------------------

    def hears(self, sender: int) -> bool:
        """Do we hold a key for ``sender``? (UAVs hear the rover only, the rover its UAVs.)"""
        if sender == self.own_id:
            return False
        if sender == ROVER_ID:
            return bool(self.keys.rover_public_keys)
        return self.own_id == ROVER_ID and sender in self._mac_keys

    def auth_length(self, sender: int, auth: bytes) -> int | None:
        """How long ``sender``'s authentication information starting ``auth`` is, if sane."""
        if sender != ROVER_ID:
            return FV.size + ECHO.size + self.mac_bytes
        if len(auth) < FV.size + 1 or auth[FV.size] > MAX_LISTED:
            return None
        return FV.size + 1 + auth[FV.size] * LISTED.size + SIGNATURE_BYTES

    def open(self, sender: int, blob: bytes, auth: bytes) -> Verdict:
        """May the frames in ``blob`` from ``sender`` be acted on? Records what it learns."""
        if not self.hears(sender):
            return Verdict.UNKNOWN_SENDER
        if self.auth_length(sender, auth) != len(auth):
            return Verdict.MALFORMED
        if sender == ROVER_ID:
            head, signature = auth[:-SIGNATURE_BYTES], auth[-SIGNATURE_BYTES:]
            message = self._message(ROVER_ID, blob, head)
            if not self._signatures.verify(self.keys.rover_public_keys, signature, message):
                return Verdict.FORGED
        else:
            head, mac = auth[: -self.mac_bytes], auth[-self.mac_bytes :]
            if not any(
                hmac.compare_digest(mac, self._mac(key, sender, blob, head))
                for key in self._mac_keys[sender]
            ):
                return Verdict.FORGED
        (fv,) = FV.unpack_from(head)
        peer = self._peers.setdefault(sender, _Peer())
        if peer.newest_fv is None or fv > peer.newest_fv:
            peer.newest_fv = fv
        if not peer.window.is_fresh(fv):
            return Verdict.REPLAYED
        if not self.one_way and not self._made_in_this_run(sender, head):
            return Verdict.STALE
        frames = parse_frames(blob, MAX_FRAMES)
        if frames is None:
            return Verdict.MALFORMED
        allowed = frame_ids_of(sender)
        if any(f.arbitration_id not in allowed for f in frames):
            return Verdict.ROLE
        peer.window.mark(fv)
        return Verdict.ACCEPTED

    def _made_in_this_run(self, sender: int, head: bytes) -> bool:
        """Did the sender hear us since we started (our FV listed or echoed)?"""
        if self._first_fv is None or self._last_fv is None:
            return False  # we have sent nothing yet: nobody can have heard us
        if sender == ROVER_ID:
            count = head[FV.size]
            at = FV.size + 1
            entries = (LISTED.unpack_from(head, at + k * LISTED.size) for k in range(count))
            low = next((fv_low for uav, fv_low in entries if uav == self.own_id), None)
        else:
            (low,) = ECHO.unpack_from(head, FV.size)
            low = None if low == NO_ECHO else low
        return low is not None and reconstruct(low, self._last_fv) >= self._first_fv
