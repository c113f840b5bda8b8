"""The rover link on a CAN bus via python-can: SocketCAN ``can0`` on the Pi, ``virtual`` in tests.

CAN needs no sealing: the bus is wired inside the vehicle stack, and every
frame already has a hardware CRC. python-can's Notifier delivers received
frames into the event loop (from the socket's file descriptor on SocketCAN,
from a short-timeout thread on ``virtual``), so no wait blocks the loop.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Self

import can

from rover_link.transports.base import Frame, Transport, TransportError

NOTIFIER_POLL_S = 0.1


@dataclass(frozen=True)
class CanSettings:
    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int | None = None


class CanTransport(Transport):
    """Owns ``bus`` from construction on and shuts it down in ``close``."""

    name = "can"

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self._reader = can.AsyncBufferedReader()
        self._notifier = can.Notifier(
            bus, [self._reader], timeout=NOTIFIER_POLL_S, loop=asyncio.get_running_loop()
        )
        self._closed = False

    @classmethod
    async def open(cls, settings: CanSettings) -> Self:
        options: dict[str, object] = {"interface": settings.interface, "channel": settings.channel}
        if settings.bitrate is not None:
            options["bitrate"] = settings.bitrate
        try:
            bus = can.Bus(**options)
        except (can.CanError, OSError, ValueError) as exc:
            where = f"{settings.interface}:{settings.channel}"
            raise TransportError(f"can: cannot open {where}: {exc}") from exc
        return cls(bus)

    async def send(self, frame: Frame) -> None:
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
