"""Rover-link transports with their real parts: UDP on 127.0.0.1, pyserial's loop://, virtual CAN.

Every kind of bad radio packet (forged, replayed, truncated, bit-flipped) is
dropped, counted, and never handed to the caller; the UAV client turns a
silent link into "no flag", on which the automaton holds.
"""

import asyncio
import itertools
import socket

import pytest
import serial
from link_fixtures import fleet, radio_link

from companion.landing.automaton import AutomatonConfig, LandingAutomaton
from companion.rover_client import RoverLinkClient
from rover_link.codec import RoverLinkCodec
from rover_link.freshness_counter import PacketCounter
from rover_link.link_security import ROVER_ID
from rover_link.messages import LandingFlag, RoverState, UavPhase, UavStatus
from rover_link.transports import Frame, TransportError, transport_class
from rover_link.transports.can_transport import CanSettings, CanTransport
from rover_link.transports.radio_framing import PacketOpener, PacketSealer
from rover_link.transports.serial_radio import SerialRadioTransport, stuff
from rover_link.transports.udp_radio import UdpRadioTransport, UdpSettings

KEYS = fleet([1, 2, 3, 7])
OTHER = fleet([7])  # a second fleet: its rover's signatures mean nothing to ours
LOOPBACK = "127.0.0.1"
WAIT_S = 2.0
FRAME = Frame(0x100, b"\x01\x02\x03")
CODEC = RoverLinkCodec()
_channels = itertools.count()


def _flip_bit(packet: bytes, index: int) -> bytes:
    return packet[:index] + bytes([packet[index] ^ 0x10]) + packet[index + 1 :]


async def _udp(own_id, peers=(), one_way=False):
    settings = UdpSettings(
        bind=(LOOPBACK, 0), peers=tuple(peers), keys=KEYS[own_id], one_way=one_way
    )
    return await UdpRadioTransport.open(settings)


def _rover_sealer(keys=KEYS[ROVER_ID], start=1):
    return PacketSealer(radio_link(keys, start))


async def _drain(transport, timeout_s=0.3):
    frames = []
    while (frame := await transport.recv(timeout_s)) is not None:
        frames.append(frame)
    return frames


# -- the packet format on its own ----------------------------------------------------------------


def test_a_radio_packet_opens_for_the_fleet_it_was_signed_for_only():
    sealer = _rover_sealer()
    ours = PacketOpener(radio_link(KEYS[1], one_way=True))
    theirs = PacketOpener(radio_link(OTHER[7], one_way=True))
    assert ours.open(sealer.seal([FRAME, Frame(0x7FF, b"")])) is None  # not a rover frame
    assert ours.stats.role == 1
    good = sealer.seal([FRAME])
    assert ours.open(good) == [FRAME]
    assert theirs.open(good) is None
    assert theirs.stats.forged == 1


def test_counter_file_keeps_counters_rising_across_a_restart_with_the_clock_behind(tmp_path):
    state = tmp_path / "counter"
    first = PacketCounter(start=1_000_000, state_file=state, block=16)
    used = [first.next() for _ in range(40)]
    restarted = PacketCounter(start=0, state_file=state, block=16)  # clock reset to 0
    assert restarted.next() > max(used)


# -- UDP on 127.0.0.1 -------------------------------------------------------------------------


@pytest.mark.asyncio
async def test_udp_frames_sent_together_arrive_in_one_datagram_in_order():
    receiver = await _udp(1, one_way=True)
    sender = await _udp(ROVER_ID, peers=[receiver.local_address])
    try:
        ids = [0x100, 0x101, 0x102, 0x110, 0x111, 0x112, 0x113, 0x114]
        frames = [Frame(i, bytes([k])) for k, i in enumerate(ids)]
        await sender.send_all(frames)
        got = [await receiver.recv(WAIT_S) for _ in frames]
        assert got == frames
        assert sender.stats.sent == 1
        assert receiver.stats.accepted == 1
    finally:
        await sender.close()
        await receiver.close()


@pytest.mark.asyncio
async def test_udp_drops_and_counts_forged_replayed_truncated_and_corrupted_datagrams():
    receiver = await _udp(7, one_way=True)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        genuine_sender = _rover_sealer()
        genuine = genuine_sender.seal([FRAME])
        forged = _rover_sealer(OTHER[ROVER_ID], start=2).seal([Frame(0x100, b"\xff")])
        flipped = _flip_bit(genuine_sender.seal([FRAME]), 16)
        truncated = genuine_sender.seal([FRAME])[:-6]
        for datagram in (genuine, forged, genuine, truncated, flipped):
            attacker.sendto(datagram, receiver.local_address)
        assert await _drain(receiver) == [FRAME]
        stats = receiver.stats
        assert (stats.received, stats.accepted) == (5, 1)
        assert (stats.forged, stats.replayed, stats.truncated, stats.corrupted) == (1, 1, 1, 1)
    finally:
        attacker.close()
        await receiver.close()


@pytest.mark.asyncio
async def test_udp_bit_flip_with_a_recomputed_crc_is_caught_by_the_mac():
    import zlib

    receiver = await _udp(7, one_way=True)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        body = _flip_bit(_rover_sealer().seal([FRAME]), 10)[:-4]
        attacker.sendto(body + zlib.crc32(body).to_bytes(4, "big"), receiver.local_address)
        assert await _drain(receiver) == []
        assert receiver.stats.forged == 1
    finally:
        attacker.close()
        await receiver.close()


@pytest.mark.asyncio
async def test_udp_transport_does_not_hear_its_own_packets():
    node = await _udp(ROVER_ID)
    node.peers = (node.local_address,)  # as a Wi-Fi broadcast comes back to its sender
    try:
        await node.send(FRAME)
        assert await node.recv(0.3) is None
        assert node.stats.echoes == 1
    finally:
        await node.close()


@pytest.mark.asyncio
async def test_udp_recv_on_a_silent_link_returns_none_in_time():
    node = await _udp(1)
    try:
        loop = asyncio.get_running_loop()
        started = loop.time()
        assert await node.recv(0.2) is None
        assert loop.time() - started < 1.0
    finally:
        await node.close()


@pytest.mark.asyncio
async def test_udp_send_after_close_is_refused():
    node = await _udp(1, peers=[(LOOPBACK, 9)])
    await node.close()
    await node.close()
    with pytest.raises(TransportError):
        await node.send(FRAME)


# -- serial radio over loop:// -------------------------------------------------------------------


@pytest.mark.asyncio
async def test_serial_drops_and_counts_forged_replayed_truncated_and_corrupted_packets():
    port = serial.serial_for_url("loop://", timeout=0.05)
    radio = SerialRadioTransport(port, radio_link(KEYS[7], one_way=True))
    try:
        other = _rover_sealer()
        genuine = other.seal([FRAME])
        forged = _rover_sealer(OTHER[ROVER_ID], start=2).seal([FRAME])
        flipped = _flip_bit(other.seal([FRAME]), 20)
        truncated = other.seal([FRAME])[:-5]
        later = other.seal([Frame(0x101, b"\x09")])
        stream = b"".join(stuff(p) for p in (genuine, forged, genuine, truncated, flipped))
        # Line noise between packets: the next delimiter resynchronises the reader.
        stream += b"\x13\x37noise" + stuff(later)
        port.write(stream)
        assert await _drain(radio) == [FRAME, Frame(0x101, b"\x09")]
        stats = radio.stats
        assert stats.accepted == 2
        assert (stats.forged, stats.replayed, stats.truncated) == (1, 1, 1)
        assert stats.corrupted == 2  # the flipped packet and the noise
    finally:
        await radio.close()
    assert not port.is_open


@pytest.mark.asyncio
async def test_serial_radio_echo_of_its_own_packet_is_not_delivered():
    port = serial.serial_for_url("loop://", timeout=0.05)
    radio = SerialRadioTransport(port, radio_link(KEYS[ROVER_ID]))
    try:
        await radio.send_all([FRAME, FRAME])
        assert await radio.recv(0.3) is None
        assert (radio.stats.sent, radio.stats.echoes) == (1, 1)
    finally:
        await radio.close()


@pytest.mark.asyncio
async def test_serial_radio_opens_a_pyserial_url_from_settings():
    from rover_link.transports.serial_radio import SerialSettings

    keys = KEYS[3]
    radio = await SerialRadioTransport.open(SerialSettings("loop://", 57600, keys))
    try:
        radio.port.write(stuff(_rover_sealer().seal([FRAME])))  # not heard by the rover yet
        assert await radio.recv(0.3) is None
        assert radio.stats.stale == 1
    finally:
        await radio.close()


# -- CAN on python-can's virtual bus -------------------------------------------------------------


def _virtual(channel=None):
    channel = channel or f"coopland-test-{next(_channels)}"
    return {
        own: CanSettings(keys=KEYS[own], interface="virtual", channel=channel)
        for own in (ROVER_ID, 1, 2)
    }


async def _can_pair(uav_id=1):
    """The rover and a UAV on one virtual bus, past the handshake (each heard the other)."""
    settings = _virtual()
    rover, uav = (
        await CanTransport.open(settings[ROVER_ID]),
        await CanTransport.open(settings[uav_id]),
    )
    await rover.send_all(CODEC.encode_flag(LandingFlag(0.0, False, None, (), seq=0)))
    await uav.recv(0.2)  # refused (not heard yet), but the UAV learns the rover's FV
    await uav.send(CODEC.encode_status(UavStatus(0.0, uav_id, UavPhase.IDLE, seq=0)))
    assert await rover.recv(WAIT_S) is not None
    return rover, uav


@pytest.mark.asyncio
async def test_can_frames_cross_a_virtual_bus_only_with_their_authenticator():
    rover, uav = await _can_pair()
    try:
        frames = CODEC.encode_flag(LandingFlag(1.0, True, 2, (2, 1), seq=3))
        await rover.send_all(frames)
        assert [await uav.recv(WAIT_S) for _ in frames] == frames
        assert await rover.recv(0.1) is None  # a bus does not hear itself
    finally:
        await rover.close()
        await uav.close()
        await uav.close()


def test_registry_maps_config_names_to_transports():
    assert transport_class("udp") is UdpRadioTransport
    assert transport_class("can") is CanTransport
    assert transport_class("serial") is SerialRadioTransport
    with pytest.raises(ValueError, match="known: can, serial, udp"):
        transport_class("carrier-pigeon")


# -- the UAV client --------------------------------------------------------------------------


class _Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


@pytest.mark.asyncio
async def test_client_holds_when_the_link_goes_silent():
    rover, uav_side = await _can_pair()
    clock = _Clock()
    automaton = LandingAutomaton(1, AutomatonConfig())
    try:
        async with RoverLinkClient(uav_side, uav_id=1, max_age_s=0.5, clock=clock) as client:
            assert client.latest_flag() is None  # nothing heard yet: hold
            flag = LandingFlag(5.0, True, 1, (1, 2), seq=1)
            state = RoverState(5.0, (1.0, 2.0, 0.4), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
            await rover.send_all(CODEC.encode_flag(flag) + CODEC.encode_rover_state(state, 1))
            async with asyncio.timeout(WAIT_S):
                while client.latest_flag() is None or client.latest_rover_state() is None:
                    await asyncio.sleep(0.01)
            assert client.latest_flag() == flag
            assert automaton.cleared_to_land(client.latest_flag())
            clock.now += 0.6  # the rover says nothing more
            assert client.latest_flag() is None
            assert client.latest_rover_state() is None
            assert not automaton.cleared_to_land(client.latest_flag())
    finally:
        await rover.close()
        await uav_side.close()


@pytest.mark.asyncio
async def test_client_reports_its_phase_to_the_rover():
    rover, uav_side = await _can_pair(uav_id=2)
    try:
        client = RoverLinkClient(uav_side, uav_id=2, max_age_s=0.5)
        await client.report(UavPhase.LANDED)
        await client.report(UavPhase.TAKING_OFF)
        decoded = [CODEC.decode(await rover.recv(WAIT_S)) for _ in range(2)]
        assert [(s.uav_id, s.phase, s.seq) for s in decoded if isinstance(s, UavStatus)] == [
            (2, UavPhase.LANDED, 0),
            (2, UavPhase.TAKING_OFF, 1),
        ]
    finally:
        await rover.close()
        await uav_side.close()
