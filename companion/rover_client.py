"""The UAV's end of the rover link: what the rover last said, and only while it is fresh.

A UAV may descend only on a flag it has *just* heard: a link that went silent
says nothing about the rover now, so ``flag()`` turns ``None`` once the last
flag is older than ``max_age_s`` on this UAV's own clock, and the automaton
then holds (``cleared_to_land(None)`` is False). The rover's timestamps are on
its clock, not ours, so they cannot judge age; the time of receipt does.

``RoverLinkState`` is that rule, pure (frames and receive times in, messages
out); ``RoverLinkClient`` is the asyncio shell that feeds it from a transport
and sends this UAV's status back.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from types import TracebackType
from typing import Self, TypeVar

from rover_link.codec import STATUS_SEQ_BITS, FrameAssembler, RoverLinkCodec, SequenceCounter
from rover_link.messages import LandingFlag, RoverState, UavPhase, UavStatus
from rover_link.transports.base import Frame, Transport, TransportError

log = logging.getLogger(__name__)

RECV_POLL_S = 0.2
_M = TypeVar("_M", LandingFlag, RoverState)
ERROR_BACKOFF_S = 0.5


class RoverLinkState:
    """The latest flag and rover state with their receive times; stale ones read as ``None``."""

    def __init__(self, max_age_s: float, codec: RoverLinkCodec | None = None) -> None:
        if max_age_s <= 0:
            raise ValueError(f"max_age_s must be > 0, got {max_age_s}")
        self.max_age_s = max_age_s
        self.assembler = FrameAssembler(max_age_s, codec)
        self._flag: tuple[LandingFlag, float] | None = None
        self._rover: tuple[RoverState, float] | None = None

    def on_frame(self, frame: Frame, received_s: float) -> None:
        message = self.assembler.feed(frame, received_s)
        if isinstance(message, LandingFlag):
            self._flag = (message, received_s)
        elif isinstance(message, RoverState):
            self._rover = (message, received_s)
        # UavStatus of other UAVs shares the bus: not ours to act on.

    def _fresh(self, latest: tuple[_M, float] | None, now_s: float) -> _M | None:
        if latest is None or now_s - latest[1] > self.max_age_s:
            return None
        return latest[0]

    def flag(self, now_s: float) -> LandingFlag | None:
        return self._fresh(self._flag, now_s)

    def rover_state(self, now_s: float) -> RoverState | None:
        return self._fresh(self._rover, now_s)


class RoverLinkClient:
    """Listens to the rover in a background task and reports this UAV's phase.

    The caller owns ``transport`` (opens and closes it); the client owns its
    receive task, started by ``start()`` or ``async with`` and ended by
    ``stop()``.
    """

    def __init__(
        self,
        transport: Transport,
        uav_id: int,
        max_age_s: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.transport = transport
        self.uav_id = uav_id
        self.clock = clock
        self.codec = RoverLinkCodec()
        self.state = RoverLinkState(max_age_s, self.codec)
        self._status_seq = SequenceCounter(STATUS_SEQ_BITS)
        self._task: asyncio.Task[None] | None = None

    def latest_flag(self) -> LandingFlag | None:
        return self.state.flag(self.clock())

    def latest_rover_state(self) -> RoverState | None:
        return self.state.rover_state(self.clock())

    async def report(self, phase: UavPhase) -> None:
        """Send this UAV's phase once; raises TransportError if the link refuses it."""
        status = UavStatus(
            t_s=self.clock(), uav_id=self.uav_id, phase=phase, seq=self._status_seq.next()
        )
        await self.transport.send(self.codec.encode_status(status))

    async def _receive(self) -> None:
        while True:
            try:
                frame = await self.transport.recv(RECV_POLL_S)
            except TransportError as exc:
                log.warning("rover link: receive failed: %s", exc)
                await asyncio.sleep(ERROR_BACKOFF_S)
                continue
            if frame is not None:
                self.state.on_frame(frame, self.clock())

    def start(self) -> None:
        if self._task is None:
            self._task = asyncio.get_running_loop().create_task(
                self._receive(), name=f"rover-link-client uav {self.uav_id}"
            )

    async def stop(self) -> None:
        task, self._task = self._task, None
        if task is None:
            return
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task

    async def __aenter__(self) -> Self:
        self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.stop()
