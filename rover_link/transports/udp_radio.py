"""The radio link as UDP datagrams over Wi-Fi, one authenticated packet per datagram.

Wi-Fi is shared with anyone in range, so every datagram is sealed and checked
by ``radio_framing``; nothing forged, replayed, truncated or corrupted reaches
the caller. Received frames wait in a bounded queue: a reader that falls
behind loses the oldest frames (counted), never the newest — the newest flag
is the one that matters.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Self

from rover_link.freshness_counter import PacketCounter
from rover_link.link_security import LinkKeys, SecureLink
from rover_link.transports.base import Frame, Transport, TransportError
from rover_link.transports.radio_framing import (
    MAC_BYTES,
    MAX_FRAMES_PER_PACKET,
    TRANSPORT,
    PacketOpener,
    PacketSealer,
    RadioStats,
)

log = logging.getLogger(__name__)

Address = tuple[str, int]
QUEUE_FRAMES = 1024
CLOSE_TIMEOUT_S = 1.0


@dataclass(frozen=True)
class UdpSettings:
    bind: Address
    peers: tuple[Address, ...]
    keys: LinkKeys
    allow_broadcast: bool = False
    counter_file: Path | None = None
    one_way: bool = False
    """A receiver that never answers (the emulator's rover-state feed): see link_security."""


def secure_link(keys: LinkKeys, counter_file: Path | None, one_way: bool = False) -> SecureLink:
    """The radio's end of the secured link, its FVs kept rising in ``counter_file``."""
    try:
        counter = PacketCounter(state_file=counter_file)
    except (OSError, ValueError) as exc:
        raise TransportError(f"radio: counter file: {exc}") from exc
    return SecureLink(keys, counter, TRANSPORT, MAC_BYTES, one_way=one_way)


class _Receiver(asyncio.DatagramProtocol):
    def __init__(self, opener: PacketOpener) -> None:
        self.opener = opener
        self.frames: asyncio.Queue[Frame] = asyncio.Queue(QUEUE_FRAMES)
        self.closed: asyncio.Future[None] = asyncio.get_running_loop().create_future()

    def datagram_received(self, data: bytes, addr: tuple[str | object, int]) -> None:
        frames = self.opener.open(data)
        for frame in frames or ():
            if self.frames.full():
                self.frames.get_nowait()
                self.opener.stats.overflowed += 1
            self.frames.put_nowait(frame)

    def error_received(self, exc: Exception) -> None:
        # ICMP "port unreachable" from a peer that is not listening yet: not fatal.
        self.opener.stats.send_errors += 1
        log.debug("udp radio: %s", exc)

    def connection_lost(self, exc: Exception | None) -> None:
        if not self.closed.done():
            self.closed.set_result(None)


class UdpRadioTransport(Transport):
    """Sends every packet to each of ``peers``; passes on what ``link_security`` accepts."""

    name = "udp"

    def __init__(
        self,
        endpoint: asyncio.DatagramTransport,
        receiver: _Receiver,
        sealer: PacketSealer,
        peers: Sequence[Address],
    ) -> None:
        self._endpoint = endpoint
        self._receiver = receiver
        self._sealer = sealer
        self.peers = tuple(peers)

    @classmethod
    async def open(cls, settings: UdpSettings) -> Self:
        link = secure_link(settings.keys, settings.counter_file, settings.one_way)
        opener, sealer = PacketOpener(link), PacketSealer(link)
        loop = asyncio.get_running_loop()
        try:
            endpoint, receiver = await loop.create_datagram_endpoint(
                lambda: _Receiver(opener),
                local_addr=settings.bind,
                allow_broadcast=settings.allow_broadcast,
            )
        except OSError as exc:
            raise TransportError(f"udp radio: cannot bind {settings.bind}: {exc}") from exc
        return cls(endpoint, receiver, sealer, settings.peers)

    @property
    def local_address(self) -> Address:
        host, port = self._endpoint.get_extra_info("sockname")[:2]
        return (host, port)

    @property
    def stats(self) -> RadioStats:
        return self._receiver.opener.stats

    async def send(self, frame: Frame) -> None:
        await self.send_all([frame])

    async def send_all(self, frames: Sequence[Frame]) -> None:
        if self._endpoint.is_closing():
            raise TransportError("udp radio: closed")
        for start in range(0, len(frames), MAX_FRAMES_PER_PACKET):
            packet = self._sealer.seal(list(frames[start : start + MAX_FRAMES_PER_PACKET]))
            for peer in self.peers:
                try:
                    self._endpoint.sendto(packet, peer)
                except OSError as exc:
                    self.stats.send_errors += 1
                    raise TransportError(f"udp radio: send to {peer}: {exc}") from exc
            self.stats.sent += 1

    async def recv(self, timeout_s: float) -> Frame | None:
        try:
            async with asyncio.timeout(timeout_s):  # not wait_for: see transports.base
                return await self._receiver.frames.get()
        except TimeoutError:
            return None

    async def close(self) -> None:
        if not self._endpoint.is_closing():
            self._endpoint.close()
        try:
            await asyncio.wait_for(asyncio.shield(self._receiver.closed), CLOSE_TIMEOUT_S)
        except TimeoutError:
            log.warning("udp radio: socket did not report closed within %.1f s", CLOSE_TIMEOUT_S)
