"""The rover link in fast mode: the real coordinator and codec over python-can's virtual bus.

Fast mode runs the rover's side (``RoverCoordinator``, the daemon's schedule)
and each UAV's side (``RoverLinkState``, the companion's receiver) in one
process, and every message between them goes through the DBC encoding onto a
python-can ``virtual`` bus and back — so the bytes of the protocol, its
scaling, sequence counters and staleness rules are exercised in every run,
not just in the link's own tests.

Why synchronous: python-can's virtual bus hands a sent frame to every other
bus on the channel inside ``send()``, so polling ``recv(timeout=0)`` right
after a broadcast reads exactly what was sent, in order, with no thread and
no wall clock. The run stays a pure function of scenario and seed. (The
asyncio transports, ``CanTransport`` with a Notifier, are what the services
use; here nothing may depend on thread timing.) Each run gets its own
channel name, so runs in one process — tests, campaign workers — never hear
each other.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass

import can

from companion.landing.uav_phase import phase_of
from companion.messages import FlightMode, TargetEstimate
from companion.rover_client import RoverLinkState
from rover_link.codec import (
    ROVER_SEQ_BITS,
    STATUS_SEQ_BITS,
    FrameAssembler,
    RoverLinkCodec,
    SequenceCounter,
)
from rover_link.coordinator import RoverCoordinator
from rover_link.landing_policy import SafetyThresholds
from rover_link.messages import LandingFlag, RoverState, UavPhase, UavStatus
from rover_link.transports.base import Frame

_CHANNELS = itertools.count()


@dataclass
class LinkStats:
    frames_to_uavs: int = 0
    frames_to_rover: int = 0


def _send(bus: can.BusABC, frame: Frame) -> None:
    bus.send(
        can.Message(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False)
    )


def _drain(bus: can.BusABC) -> list[Frame]:
    frames = []
    while (message := bus.recv(timeout=0.0)) is not None:
        frames.append(Frame(message.arbitration_id, bytes(message.data)))
    return frames


class _UavEnd:
    def __init__(
        self, uav_id: int, bus: can.BusABC, codec: RoverLinkCodec, max_age_s: float
    ) -> None:
        self.uav_id = uav_id
        self.bus = bus
        self.codec = codec
        self.state = RoverLinkState(max_age_s, codec)
        self.status_seq = SequenceCounter(STATUS_SEQ_BITS)
        self.last_phase: UavPhase | None = None
        self.next_report_s = 0.0
        self.heard_broadcasts = 0


class FastRoverLink:
    """One rover and its UAVs on a private virtual CAN channel; close() releases the buses."""

    def __init__(
        self,
        thresholds: SafetyThresholds,
        uav_ids: list[int],
        *,
        landing_timeout_s: float = 120.0,
        max_age_s: float = 0.5,
        rate_hz: float = 10.0,
    ) -> None:
        self.period_s = 1.0 / rate_hz
        self._next_broadcast_s = 0.0
        self._broadcasts = 0
        self._last_flag: LandingFlag | None = None
        self.channel = f"coopland-fast-{os.getpid()}-{next(_CHANNELS)}"
        self.codec = RoverLinkCodec()
        self.coordinator = RoverCoordinator(
            thresholds, uav_ids, landing_timeout_s, rover_max_age_s=max_age_s
        )
        self._rover_bus = can.Bus(
            interface="virtual", channel=self.channel, receive_own_messages=False
        )
        self._rover_assembler = FrameAssembler(max_age_s, self.codec)
        self._rover_seq = SequenceCounter(ROVER_SEQ_BITS)
        self._uavs = {
            uav_id: _UavEnd(uav_id, self._bus(), self.codec, max_age_s) for uav_id in uav_ids
        }
        self.stats = LinkStats()

    def _bus(self) -> can.BusABC:
        return can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False)

    # -- the rover's side ------------------------------------------------------------------

    def broadcast(self, rover: RoverState) -> LandingFlag:
        """The rover's cycle at ``rate_hz``: hear the UAVs, decide, send flag and state.

        Called every control cycle; between its own cycles it returns the flag
        it last sent. 10 Hz is a CAN rover's usual rate, and the DBC encoding of
        every frame is most of fast mode's link cost.
        """
        now = rover.t_s
        if self._last_flag is not None and now + 1e-9 < self._next_broadcast_s:
            return self._last_flag
        self._next_broadcast_s = now + self.period_s
        for frame in _drain(self._rover_bus):
            message = self._rover_assembler.feed(frame, now)
            if isinstance(message, UavStatus):
                self.coordinator.on_status(message, now)
        self.coordinator.on_rover_state(rover, now)
        flag = self.coordinator.tick(now)
        frames = self.codec.encode_flag(flag)
        frames += self.codec.encode_rover_state(rover, self._rover_seq.next())
        for frame in frames:
            _send(self._rover_bus, frame)
        self._broadcasts += 1
        self.stats.frames_to_uavs += len(frames)
        self.coordinator.drain_events()  # the daemon logs these; fast mode has no log
        self._last_flag = flag
        return flag

    # -- a UAV's side ----------------------------------------------------------------------

    def hear(self, uav_id: int, now_s: float) -> tuple[LandingFlag | None, RoverState | None]:
        """What this UAV's companion has heard and still trusts: flag and rover state, or None."""
        end = self._uavs[uav_id]
        if end.heard_broadcasts != self._broadcasts:  # all a UAV acts on comes from the rover
            end.heard_broadcasts = self._broadcasts
            for frame in _drain(end.bus):
                end.state.on_frame(frame, now_s)
        return end.state.flag(now_s), end.state.rover_state(now_s)

    def report(self, uav_id: int, phase: UavPhase, now_s: float) -> None:
        end = self._uavs[uav_id]
        status = UavStatus(now_s, uav_id, phase, seq=end.status_seq.next())
        _send(end.bus, self.codec.encode_status(status))
        self.stats.frames_to_rover += 1

    def report_mode(
        self, uav_id: int, mode: FlightMode, estimate: TargetEstimate | None, now_s: float
    ) -> None:
        """The companion's status report: at ``rate_hz``, and at once when the phase changes."""
        end = self._uavs[uav_id]
        phase = phase_of(mode, estimate)
        if phase is end.last_phase and now_s + 1e-9 < end.next_report_s:
            return
        end.last_phase = phase
        end.next_report_s = now_s + self.period_s
        self.report(uav_id, phase, now_s)

    def close(self) -> None:
        self._rover_bus.shutdown()
        for end in self._uavs.values():
            end.bus.shutdown()
