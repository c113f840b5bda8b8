"""The rover link on a CAN bus via python-can: SocketCAN ``can0`` on the Pi, ``virtual`` in tests.

A bus is no proof of origin: any node on it (or anything spliced into it) can
send any identifier, so the link is secured the SecOC way (``secoc_can``):
what is sent carries its authenticator frames, and ``recv`` returns only
frames an authenticator vouched for. python-can's Notifier delivers received
frames into the event loop (from the socket's file descriptor on SocketCAN,
from a short-timeout thread on ``virtual``), so no wait blocks the loop.
"""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Self

import can

from rover_link.freshness_counter import PacketCounter
from rover_link.link_security import MAX_FRAMES, LinkKeys, SecureLink
from rover_link.transports.base import Frame, Transport, TransportError
from rover_link.transports.secoc_can import (
    MAC_BYTES,
    TRANSPORT,
    SecOcReceiver,
    SecOcSender,
    SecOcStats,
)

NOTIFIER_POLL_S = 0.1


@dataclass(frozen=True)
class CanSettings:
    keys: LinkKeys
    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int | None = None
    counter_file: Path | None = None


def secoc_link(keys: LinkKeys, counter_file: Path | None) -> SecureLink:
    try:
        counter = PacketCounter(state_file=counter_file)
    except (OSError, ValueError) as exc:
        raise TransportError(f"can: counter file: {exc}") from exc
    return SecureLink(keys, counter, TRANSPORT, MAC_BYTES)


class CanTransport(Transport):
    """Owns ``bus`` from construction on and shuts it down in ``close``."""

    name = "can"

    def __init__(self, bus: can.BusABC, link: SecureLink) -> None:
        self.bus = bus
        self._sender = SecOcSender(link)
        self._receiver = SecOcReceiver(link)
        self._released: deque[Frame] = deque()
        self._reader = can.AsyncBufferedReader()
        self._notifier = can.Notifier(
            bus, [self._reader], timeout=NOTIFIER_POLL_S, loop=asyncio.get_running_loop()
        )
        self._closed = False

    @property
    def stats(self) -> SecOcStats:
        return self._receiver.stats

    @classmethod
    async def open(cls, settings: CanSettings) -> Self:
        link = secoc_link(settings.keys, settings.counter_file)
        options: dict[str, object] = {"interface": settings.interface, "channel": settings.channel}
        if settings.bitrate is not None:
            options["bitrate"] = settings.bitrate
        try:
            bus = can.Bus(**options)
        except (can.CanError, OSError, ValueError) as exc:
            where = f"{settings.interface}:{settings.channel}"
            raise TransportError(f"can: cannot open {where}: {exc}") from exc
        return cls(bus, link)

    async def send(self, frame: Frame) -> None:
        await self.send_all([frame])

    async def send_all(self, frames: Sequence[Frame]) -> None:
        """The frames, then their authenticator (``secoc_can``), in this order on the bus."""
        for start in range(0, len(frames), MAX_FRAMES):
            for frame in self._sender.secure(list(frames[start : start + MAX_FRAMES])):
                self._send_one(frame)

    def _send_one(self, frame: Frame) -> None:
        if self._closed:
            raise TransportError("can: closed")
        message = can.Message(
            arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False
        )
        try:
            # SocketCAN reports a full transmit queue (ENOBUFS) at once instead of blocking.
            self.bus.send(message, timeout=0.0)
        except can.CanError as exc:
            raise TransportError(f"can: send {frame.arbitration_id:#x} failed: {exc}") from exc

    async def recv(self, timeout_s: float) -> Frame | None:
        """The next authenticated frame, or ``None`` if none within ``timeout_s``."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not self._released:
            frame = await self._recv_raw(deadline - loop.time())
            if frame is None:
                return None
            self._released.extend(self._receiver.feed(frame))
        return self._released.popleft()

    async def _recv_raw(self, timeout_s: float) -> Frame | None:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            remaining = deadline - loop.time()
            if remaining <= 0:
                return None
            try:
                async with asyncio.timeout(remaining):  # not wait_for: see transports.base
                    message = await self._reader.get_message()
            except TimeoutError:
                return None
            if (
                message.is_error_frame
                or message.is_remote_frame
                or message.is_extended_id
                or message.is_fd
            ):
                continue  # not one of ours: the link only uses classic data frames, 11-bit ids
            return Frame(message.arbitration_id, bytes(message.data))

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._notifier.stop(timeout=NOTIFIER_POLL_S * 5)
        self.bus.shutdown()
