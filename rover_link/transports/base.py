"""The one interface every rover-link transport implements, and the registry that picks one.

Like python-can's ``BusABC``: the daemon, the UAV client and the tests speak
only ``send`` / ``recv`` / ``close`` of CAN-style frames, so CAN, the UDP
radio and the serial radio are interchangeable by a name in the config.
``recv`` takes a timeout because every wait on the outside world must end:
``None`` means "nothing arrived in time", which the callers treat as silence.

Timeouts are ``async with asyncio.timeout(...)``, never ``asyncio.wait_for``:
on Python 3.11, ``wait_for`` swallows a cancellation that lands in the same
loop iteration as the awaited item (CPython gh-86296, fixed in 3.12), and a
``while True: await link.recv(...)`` task then never ends — seen as a rover
daemon ignoring SIGTERM about one hil run in four while frames were flowing.
"""

from __future__ import annotations

import abc
import importlib
from collections.abc import Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Any, ClassVar, Self

MAX_STANDARD_ID = 0x7FF
MAX_CLASSIC_DLC = 8


@dataclass(frozen=True, slots=True)
class Frame:
    """One classic CAN frame with a standard 11-bit identifier, whatever carries it."""

    arbitration_id: int
    data: bytes

    def __post_init__(self) -> None:
        if not 0 <= self.arbitration_id <= MAX_STANDARD_ID:
            raise ValueError(f"arbitration id {self.arbitration_id:#x} is not an 11-bit id")
        if len(self.data) > MAX_CLASSIC_DLC:
            raise ValueError(f"{len(self.data)} data bytes; a classic CAN frame holds at most 8")


class TransportError(Exception):
    """The link refused or failed a send; the caller decides whether to retry next cycle."""


class Transport(abc.ABC):
    """A link that moves frames between the rover and the UAVs."""

    name: ClassVar[str]

    @classmethod
    @abc.abstractmethod
    async def open(cls, settings: Any) -> Self:
        """Open the link from its validated settings (the matching ``*Settings`` dataclass)."""

    @abc.abstractmethod
    async def send(self, frame: Frame) -> None:
        """Send one frame; raises ``TransportError`` when the link refuses it."""

    async def send_all(self, frames: Sequence[Frame]) -> None:
        """Send frames that belong together; radios put them in one packet, CAN sends in turn."""
        for frame in frames:
            await self.send(frame)

    @abc.abstractmethod
    async def recv(self, timeout_s: float) -> Frame | None:
        """The next frame received, or ``None`` if none arrived within ``timeout_s``."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Release the link; safe to call twice."""

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()


# Config name -> (module, class), imported on first use as python-can's BACKENDS
# are: a rover wired for CAN never imports pyserial, and codec users import no backend.
TRANSPORTS: dict[str, tuple[str, str]] = {
    "can": ("rover_link.transports.can_transport", "CanTransport"),
    "udp": ("rover_link.transports.udp_radio", "UdpRadioTransport"),
    "serial": ("rover_link.transports.serial_radio", "SerialRadioTransport"),
}


def transport_class(name: str) -> type[Transport]:
    try:
        module_name, class_name = TRANSPORTS[name]
    except KeyError:
        known = ", ".join(sorted(TRANSPORTS))
        raise ValueError(f"unknown transport {name!r} (known: {known})") from None
    cls = getattr(importlib.import_module(module_name), class_name)
    assert issubclass(cls, Transport) and cls.name == name
    return cls
