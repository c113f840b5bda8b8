"""CAN secured the SecOC way: nothing reaches the codec unless its authenticator vouched for it.

The issue's findings on CAN, each now 0: injected flags obeyed, random frames
assembling into flags, an old flag replayed after a gap. Frames are fed to
``SecOcReceiver`` in bus order, as ``CanTransport`` and fast mode feed them.
"""

from __future__ import annotations

import random

from link_fixtures import can_link, fleet

from rover_link.codec import FrameAssembler, RoverLinkCodec
from rover_link.key_files import signing_key
from rover_link.link_security import ROVER_ID, LinkKeys
from rover_link.messages import LandingFlag, RoverState, UavPhase, UavStatus
from rover_link.transports.base import Frame
from rover_link.transports.secoc_can import (
    ROVER_AUTH_ID,
    UAV_AUTH_BASE_ID,
    SecOcReceiver,
    SecOcSender,
)

CODEC = RoverLinkCodec()
STATE = RoverState(1.0, (1.0, 2.0, 0.4), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)


def _cycle(seq: int, cleared: int | None = 1) -> list[Frame]:
    flag = LandingFlag(seq / 10, True, cleared, (1, 2), seq=seq)
    return CODEC.encode_flag(flag) + CODEC.encode_rover_state(STATE, seq)


class _Bus:
    """The rover and UAVs 1 and 2, each with its sender and receiver; delivers in order."""

    def __init__(self) -> None:
        keys = fleet([1, 2])
        self.keys = keys
        self.links = {end: can_link(keys[end]) for end in keys}
        self.senders = {end: SecOcSender(link) for end, link in self.links.items()}
        self.receivers = {end: SecOcReceiver(link) for end, link in self.links.items()}
        self.flags: dict[int, list[LandingFlag]] = {1: [], 2: []}
        self.assemblers = {end: FrameAssembler(0.5, CODEC) for end in keys}
        self.t = 0.0

    def deliver(self, frames: list[Frame], sender: int | None = None) -> None:
        for frame in frames:
            for end, receiver in self.receivers.items():
                if end == sender:
                    continue
                for released in receiver.feed(frame):
                    message = self.assemblers[end].feed(released, self.t)
                    if isinstance(message, LandingFlag):
                        self.flags[end].append(message)

    def rover_sends(self, seq: int, cleared: int | None = 1) -> list[Frame]:
        frames = self.senders[ROVER_ID].secure(_cycle(seq, cleared))
        self.t += 0.1
        self.deliver(frames, ROVER_ID)
        return frames

    def uav_sends(self, uav: int, seq: int) -> list[Frame]:
        status = UavStatus(seq / 10, uav, UavPhase.WAITING, seq=seq)
        frames = self.senders[uav].secure([CODEC.encode_status(status)])
        self.deliver(frames, uav)
        return frames

    def handshake(self) -> None:
        self.rover_sends(0)
        self.uav_sends(1, 0)
        self.uav_sends(2, 0)
        self.rover_sends(1)


def test_authenticated_cycles_reach_every_uav_whole():
    bus = _Bus()
    bus.handshake()
    for seq in range(2, 12):
        bus.rover_sends(seq)
    assert [f.seq for f in bus.flags[1]] == list(range(1, 12))
    assert [f.seq for f in bus.flags[2]] == list(range(1, 12))
    frames = bus.senders[ROVER_ID].secure(_cycle(12))
    assert sum(f.arbitration_id == ROVER_AUTH_ID for f in frames) == 12  # 83 bytes, 2 UAVs


def test_injected_flags_without_an_authenticator_are_never_released():
    bus = _Bus()
    bus.handshake()
    before = list(bus.flags[1])
    for seq in range(100, 300):  # an attacker on the bus, no key: plain frames, then garbage
        bus.deliver(_cycle(seq, cleared=2))
        bus.deliver([Frame(ROVER_AUTH_ID, bytes([0]) + random.randbytes(7))])
    assert bus.flags[1] == before
    assert bus.receivers[1].stats.accepted == 1  # the handshake's flag only


def test_random_frames_never_make_a_flag():
    bus = _Bus()
    bus.handshake()
    rng = random.Random(13)
    ids = [0x100, 0x101, 0x102, 0x110, 0x111, 0x112, 0x113, 0x114, ROVER_AUTH_ID]
    before = len(bus.flags[1])
    for _ in range(20_000):
        bus.deliver([Frame(rng.choice(ids), rng.randbytes(8))])
    assert len(bus.flags[1]) == before


def test_an_old_flag_replayed_after_a_gap_or_a_restart_is_refused():
    bus = _Bus()
    bus.handshake()
    recorded = [bus.rover_sends(seq, cleared=2) for seq in range(2, 50)]
    heard = len(bus.flags[2])
    bus.t += 5.0  # past max_age_s: the codec's sequence filter would start afresh
    for frames in recorded:
        bus.deliver(frames, ROVER_ID)
    assert len(bus.flags[2]) == heard
    # UAV 2 restarts: a new link end, FVs continuing higher.
    bus.links[2] = can_link(bus.keys[2], start=10**6)
    bus.senders[2], bus.receivers[2] = SecOcSender(bus.links[2]), SecOcReceiver(bus.links[2])
    for frames in recorded:
        bus.deliver(frames, ROVER_ID)
    assert len(bus.flags[2]) == heard
    assert bus.receivers[2].stats.stale == len(recorded)


def test_a_flag_signed_with_a_uavs_own_key_is_refused_by_that_uav_too():
    bus = _Bus()
    bus.handshake()
    stolen = bus.keys[2].uav_keys[2][0]
    thief = LinkKeys(ROVER_ID, signing_key=signing_key(stolen), uav_keys={2: (stolen,)})
    forger = SecOcSender(can_link(thief, start=10**9))
    heard = {end: len(flags) for end, flags in bus.flags.items()}
    for seq in range(60, 110):
        bus.deliver(forger.secure(_cycle(seq, cleared=2)))
    assert {end: len(flags) for end, flags in bus.flags.items()} == heard
    assert bus.receivers[2].stats.forged == 50


def test_a_lost_frame_drops_its_whole_cycle():
    bus = _Bus()
    bus.handshake()
    frames = bus.senders[ROVER_ID].secure(_cycle(5))
    heard = len(bus.flags[1])
    bus.deliver(frames[:1] + frames[2:], ROVER_ID)  # the queue frame lost
    assert len(bus.flags[1]) == heard
    assert bus.receivers[1].stats.malformed == 1  # fewer frames than the authenticator covers
    bus.deliver([*frames[:1], frames[0], *frames[2:]], ROVER_ID)  # ... or one in its place
    assert len(bus.flags[1]) == heard
    assert bus.receivers[1].stats.forged == 1  # the signature no longer matches


def test_frames_injected_before_a_cycle_do_not_spoil_it():
    bus = _Bus()
    bus.handshake()
    heard = len(bus.flags[1])
    bus.deliver(_cycle(77, cleared=2)[:3])  # an attacker's frames, no authenticator
    bus.rover_sends(5)
    assert [f.seq for f in bus.flags[1][heard:]] == [5]


def test_a_uavs_status_is_released_to_the_rover_only_with_its_mac():
    bus = _Bus()
    bus.handshake()
    frames = bus.uav_sends(1, 5)
    assert [f.arbitration_id for f in frames] == [0x201, *([UAV_AUTH_BASE_ID + 1] * 3)]
    assert bus.receivers[ROVER_ID].stats.accepted >= 3
    tampered = [frames[0], *frames[1:3], Frame(frames[3].arbitration_id, bytes(8))]
    accepted = bus.receivers[ROVER_ID].stats.accepted
    bus.deliver(tampered, 1)
    assert bus.receivers[ROVER_ID].stats.accepted == accepted
