"""The secured link's rules (issue 13): roles, forgery with a UAV's own key, replay across restarts.

Driven through the radio packet format (the CAN SecOC frames carry the same
authentication information: tests/test_secoc_can.py), with fresh keys for
every test and FVs chosen by the test, so each restart is explicit: a new
``SecureLink`` for the end that restarted, its FVs continuing above the old
(``PacketCounter`` guarantees that in the field).
"""

from __future__ import annotations

import secrets

import pytest
from link_fixtures import fleet, radio_link

from rover_link.codec import RoverLinkCodec
from rover_link.key_files import signing_key
from rover_link.link_security import ROVER_ID, LinkKeys, SecureLink, Verdict, frames_bytes
from rover_link.messages import LandingFlag, UavPhase, UavStatus
from rover_link.transports.radio_framing import PacketOpener, PacketSealer

CODEC = RoverLinkCodec()
RESTART_GAP = 1_000_000  # a restarted end's FVs continue far above its last run's


def _flag(seq: int, cleared: int | None = 1) -> list:
    return CODEC.encode_flag(LandingFlag(seq / 10, True, cleared, (1, 2), seq=seq))


def _status(uav: int, seq: int) -> list:
    return [CODEC.encode_status(UavStatus(seq / 10, uav, UavPhase.WAITING, seq=seq))]


class _End:
    """One end: its link, a sealer and an opener on it."""

    def __init__(self, keys: LinkKeys, start: int = 1) -> None:
        self.link = radio_link(keys, start)
        self.sealer = PacketSealer(self.link)
        self.opener = PacketOpener(self.link)

    def hears(self, packet: bytes) -> bool:
        return self.opener.open(packet) is not None


def _handshake(rover: _End, uav: _End, uav_id: int, seq: int = 0) -> None:
    """Flag, status, flag, status: afterwards each has heard the other in its run."""
    uav.hears(rover.sealer.seal(_flag(seq)))  # the UAV learns the rover's FV
    rover.hears(uav.sealer.seal(_status(uav_id, seq)))  # the rover learns the UAV's
    assert uav.hears(rover.sealer.seal(_flag(seq + 1)))
    assert rover.hears(uav.sealer.seal(_status(uav_id, seq + 1)))


def test_a_uav_acts_only_on_flags_sent_after_the_rover_heard_it():
    keys = fleet()
    rover, uav = _End(keys[0]), _End(keys[1])
    assert not rover.hears(uav.sealer.seal(_status(1, 0)))  # no rover FV heard yet to echo
    assert rover.opener.stats.stale == 1
    rover = _End(keys[0], start=RESTART_GAP)  # a rover that has not heard UAV 1 at all
    assert not uav.hears(rover.sealer.seal(_flag(1)))  # does not list UAV 1
    assert uav.opener.stats.stale == 1
    assert rover.hears(uav.sealer.seal(_status(1, 1)))  # echoes a rover FV of this run
    assert uav.hears(rover.sealer.seal(_flag(2)))  # lists an FV UAV 1 sent in this run
    assert (uav.opener.stats.accepted, rover.opener.stats.accepted) == (1, 1)


def test_within_a_run_every_copy_is_a_replay():
    keys = fleet()
    rover, uav = _End(keys[0]), _End(keys[1])
    _handshake(rover, uav, 1)
    flag = rover.sealer.seal(_flag(5))
    assert uav.hears(flag)
    assert not any(uav.hears(flag) for _ in range(10))
    assert uav.opener.stats.replayed == 10


def _forgeries_with_uav_keys(keys: dict[int, LinkKeys], overheard: bytes) -> list[bytes]:
    """Everything UAV 2's files let an attacker make that could pass for a rover flag.

    The attacker listens too (``overheard``: a rover packet), so its packets echo the rover.
    """
    thief = keys[2]
    stolen = thief.uav_keys[2][0]
    packets = []
    # 1. Flags in UAV 2's own (MACed) packets: a UAV's key may only send its status.
    thief_end = _End(thief, start=10**9)
    thief_end.hears(overheard)
    as_uav = thief_end.sealer
    packets += [as_uav.seal(_flag(seq, cleared=2)) for seq in range(50)]
    # 2. Flags claiming to be the rover, signed with a key made from UAV 2's secret.
    own_rover = LinkKeys(ROVER_ID, signing_key=signing_key(stolen), uav_keys={1: (stolen,)})
    as_rover = PacketSealer(SecureLink(own_rover, _Start(10**9), "radio", 16))
    packets += [as_rover.seal(_flag(seq, cleared=2)) for seq in range(50)]
    # 3. ... and with any other key the thief could make.
    other = LinkKeys(ROVER_ID, signing_key=signing_key(secrets.token_bytes(32)))
    as_other = PacketSealer(SecureLink(other, _Start(10**9), "radio", 16))
    packets += [as_other.seal(_flag(seq, cleared=2)) for seq in range(50)]
    return packets


class _Start:
    def __init__(self, start: int) -> None:
        self.value = start

    def next(self) -> int:
        self.value += 1
        return self.value


def test_rover_flags_forged_with_a_uavs_own_key_are_refused_by_everyone_even_that_uav():
    keys = fleet()
    rover, uav1, uav2 = _End(keys[0]), _End(keys[1]), _End(keys[2])
    _handshake(rover, uav1, 1)
    _handshake(rover, uav2, 2)
    forged = _forgeries_with_uav_keys(keys, rover.sealer.seal(_flag(3)))
    accepted = sum(end.hears(p) for end in (rover, uav1, uav2) for p in forged)
    assert accepted == 0
    assert uav1.opener.stats.forged == uav2.opener.stats.forged == 100  # no rover signature
    assert uav1.opener.stats.unknown_sender == 50  # UAVs do not hear each other
    assert uav2.opener.stats.echoes == 50  # its own id: never heard as someone else
    assert rover.opener.stats.role == 50  # UAV 2's MAC is good, but flags are not its to send


def test_a_uav_may_report_only_its_own_status():
    keys = fleet()
    rover, uav1 = _End(keys[0]), _End(keys[1])
    _handshake(rover, uav1, 1)
    assert not rover.hears(uav1.sealer.seal(_status(2, 9)))  # UAV 1 speaking for UAV 2
    assert rover.opener.stats.role == 1
    assert rover.hears(uav1.sealer.seal(_status(1, 10)))


@pytest.mark.parametrize("restarted", ["receiver", "sender", "both"])
@pytest.mark.parametrize("direction", ["flags to a UAV", "statuses to the rover"])
def test_no_old_packet_is_accepted_after_a_restart(direction, restarted):
    """200 packets recorded before a restart, replayed after it (and the handshake): 0 accepted."""
    keys = fleet()
    rover, uav = _End(keys[0]), _End(keys[1])
    _handshake(rover, uav, 1)
    if direction == "flags to a UAV":
        recorded = [rover.sealer.seal(_flag(seq)) for seq in range(10, 210)]
        assert all(uav.hears(p) for p in recorded)
        restart_rover, restart_uav = restarted != "receiver", restarted != "sender"
    else:
        recorded = [uav.sealer.seal(_status(1, seq)) for seq in range(10, 210)]
        assert all(rover.hears(p) for p in recorded)
        restart_rover, restart_uav = restarted != "sender", restarted != "receiver"
    if restart_rover:
        rover = _End(keys[0], start=RESTART_GAP)
    if restart_uav:
        uav = _End(keys[1], start=RESTART_GAP)
    receiver = uav if direction == "flags to a UAV" else rover
    replayed_before = sum(receiver.hears(p) for p in recorded)
    _handshake(rover, uav, 1, seq=300)
    replayed_after = sum(receiver.hears(p) for p in recorded)
    assert (replayed_before, replayed_after) == (0, 0)
    assert uav.hears(rover.sealer.seal(_flag(400)))  # ... and the link works on
    assert rover.hears(uav.sealer.seal(_status(1, 400)))


def test_old_packets_replayed_first_after_a_restart_do_not_stall_the_handshake():
    keys = fleet()
    rover, uav = _End(keys[0]), _End(keys[1])
    _handshake(rover, uav, 1)
    old_flags = [rover.sealer.seal(_flag(seq)) for seq in range(10, 20)]
    old_statuses = [uav.sealer.seal(_status(1, seq)) for seq in range(10, 20)]
    rover, uav = _End(keys[0], start=RESTART_GAP), _End(keys[1], start=RESTART_GAP)
    assert not any(uav.hears(p) for p in old_flags)  # heard first, before anything genuine
    assert not any(rover.hears(p) for p in old_statuses)
    assert not uav.hears(rover.sealer.seal(_flag(30)))  # not heard by the new rover yet
    assert rover.hears(uav.sealer.seal(_status(1, 30)))  # echoes flag 30, not an old one
    assert uav.hears(rover.sealer.seal(_flag(31)))


def test_a_rotation_accepts_the_old_and_the_new_key_side_by_side():
    old, new = fleet([1]), fleet([1])
    # Step 1: the UAV trusts both rover keys, the rover accepts both of UAV 1's keys.
    uav_trusting_both = LinkKeys(
        1,
        rover_public_keys=(*old[1].rover_public_keys, *new[1].rover_public_keys),
        uav_keys=old[1].uav_keys,
    )
    rover_accepting_both = LinkKeys(
        ROVER_ID,
        signing_key=old[0].signing_key,
        uav_keys={1: (*old[0].uav_keys[1], *new[1].uav_keys[1])},
    )
    rover, uav = _End(rover_accepting_both), _End(uav_trusting_both)
    _handshake(rover, uav, 1)
    # Step 2: the rover restarts signing with its new key; the UAV flies on.
    rover = _End(replace_signing(rover_accepting_both, new[0]), start=RESTART_GAP)
    _handshake(rover, uav, 1, seq=10)
    # Step 3: the UAV restarts with its new key (and only the new rover key).
    uav = _End(new[1], start=RESTART_GAP)
    _handshake(rover, uav, 1, seq=20)
    # Step 4: the old keys are gone from the rover: an end still holding them is refused.
    rover = _End(new[0], start=2 * RESTART_GAP)
    stale_uav = _End(old[1], start=2 * RESTART_GAP)
    stale_uav.hears(rover.sealer.seal(_flag(30)))
    assert not rover.hears(stale_uav.sealer.seal(_status(1, 30)))
    assert rover.opener.stats.forged == 1


def replace_signing(keys: LinkKeys, source: LinkKeys) -> LinkKeys:
    return LinkKeys(ROVER_ID, signing_key=source.signing_key, uav_keys=keys.uav_keys)


def test_the_signature_covers_the_frames():
    keys = fleet()
    rover, uav = _End(keys[0]), _End(keys[1])
    _handshake(rover, uav, 1)
    genuine = rover.link.seal(frames_bytes(_flag(7, cleared=2)))
    assert rover.link.auth_length(ROVER_ID, genuine) == len(genuine)
    tampered = frames_bytes(_flag(7, cleared=1))
    assert uav.link.open(ROVER_ID, tampered, genuine) is Verdict.FORGED
