"""The rover link in fast mode: the real coordinator and codec over python-can's virtual bus.

Fast mode runs the rover's side (``RoverCoordinator``, the daemon's schedule)
and each UAV's side (``RoverLinkState``, the companion's receiver) in one
process, and every message between them goes through the DBC encoding onto a
python-can ``virtual`` bus and back — so the bytes of the protocol, its
scaling, sequence counters and staleness rules are exercised in every run,
not just in the link's own tests — and so is the link's security: the rover's
frames carry their SecOC authenticator (Ed25519-signed), each UAV's status its
MAC, and each end acts only on what its ``SecOcReceiver`` released.

Why synchronous: python-can's virtual bus hands a sent frame to every other
bus on the channel inside ``send()``, so polling ``recv(timeout=0)`` right
after a broadcast reads exactly what was sent, in order, with no thread and
no wall clock. The run stays a pure function of scenario and seed. (The
asyncio transports, ``CanTransport`` with a Notifier, are what the services
use; here nothing may depend on thread timing.) Each run gets its own
channel name, so runs in one process — tests, campaign workers — never hear
each other.

Link faults (``[faults]``, SPEC §5.5) act on the frames between the bus and
each receiver, in both directions: each frame is lost with ``link_loss``,
delivered ``link_latency_s`` late, and nothing from the rover arrives while
the link is silent. Their randomness is the scenario seed's own stream, so a
faulty run is as reproducible as a clean one. ``rover_unsafe`` is the
daemon's emergency brake: its flag says unsafe whatever the policy thinks.
``rover_restart_at_s`` kills the daemon: it is silent (and deaf) for
``ROVER_RESTART_DOWNTIME_S`` — systemd's RestartSec plus start-up — and its
successor carries on from the state the daemon persisted
(``RoverCoordinator.snapshot``), as the real one does from its state file.

``route_window`` is the rover's knowledge of its own route (policy "route"): the
landing window at a time, asked once per broadcast cycle, from the truth of the
rover's progress along its path — a rover knows where it is on its own route
far better than the broadcast's GNSS noise says (odometry, the planned path).
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
import os
import secrets
from collections.abc import Callable
from dataclasses import dataclass

import can
import numpy as np

from companion.rover_client import RoverLinkState
from emulator.faults.schedule import FaultSpec
from rover_link.codec import (
    ROVER_SEQ_BITS,
    STATUS_SEQ_BITS,
    FrameAssembler,
    RoverLinkCodec,
    SequenceCounter,
)
from rover_link.coordinator import RoverCoordinator
from rover_link.coordinator_state import CoordinatorState
from rover_link.key_files import signing_key
from rover_link.landing_policy import SafetyThresholds
from rover_link.link_security import ROVER_ID, LinkKeys, SecureLink, SignatureCache
from rover_link.messages import LandingFlag, LandingWindow, RoverState, UavPhase, UavStatus
from rover_link.transports.base import Frame
from rover_link.transports.secoc_can import (
    MAC_BYTES,
    TRANSPORT,
    SecOcReceiver,
    SecOcSender,
    SecOcStats,
)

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


ROVER_RESTART_DOWNTIME_S = 3.0
LINK_FAULT_STREAM = 0x1117
"""Mixed into the scenario seed for the link's own random stream (loss)."""


class _FaultyChannel:
    """What goes between the bus and one receiver: lost with ``loss``, late by ``latency_s``.

    The unit is one transmission — a rover cycle (flag, state and their
    authenticators) or one status — as a radio packet carries it: a CAN
    cycle lost frame by frame would be refused whole by its authenticator
    anyway, so losing single frames would only count one loss many times.
    """

    def __init__(self, faults: FaultSpec, rng: np.random.Generator) -> None:
        self.loss = faults.link_loss
        self.latency_s = faults.link_latency_s
        self.rng = rng
        self._queue: collections.deque[tuple[float, list[Frame]]] = collections.deque()

    @property
    def clean(self) -> bool:
        return self.loss == 0.0 and self.latency_s == 0.0 and not self._queue

    def pass_on(self, frames: list[Frame], now_s: float) -> list[Frame]:
        """What comes out now of the transmission ``frames`` sent now and the late ones."""
        if frames and not (self.loss > 0.0 and self.rng.random() < self.loss):
            self._queue.append((now_s + self.latency_s, frames))
        out: list[Frame] = []
        while self._queue and self._queue[0][0] <= now_s + 1e-9:
            out.extend(self._queue.popleft()[1])
        return out


class _Counter:
    """FVs 1, 2, 3...: one run never restarts an end, and the run stays a function of its seed."""

    def __init__(self) -> None:
        self._values = itertools.count(1)

    def next(self) -> int:
        return next(self._values)


class _UavEnd:
    def __init__(
        self,
        uav_id: int,
        bus: can.BusABC,
        codec: RoverLinkCodec,
        max_age_s: float,
        down: _FaultyChannel,
        up: _FaultyChannel,
        keys: LinkKeys,
        signatures: SignatureCache,
    ) -> None:
        self.uav_id = uav_id
        self.bus = bus
        self.codec = codec
        link = SecureLink(keys, _Counter(), TRANSPORT, MAC_BYTES, signatures=signatures)
        self.sender = SecOcSender(link)
        self.receiver = SecOcReceiver(link)
        self.state = RoverLinkState(max_age_s, codec)
        self.status_seq = SequenceCounter(STATUS_SEQ_BITS)
        self.last_phase: UavPhase | None = None
        self.next_report_s = 0.0
        self.heard_broadcasts = 0
        self.down = down
        self.up = up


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
        faults: FaultSpec | None = None,
        seed: int = 0,
        route_window: Callable[[float], LandingWindow] | None = None,
    ) -> None:
        self.faults = faults or FaultSpec()
        self.route_window = route_window
        self.period_s = 1.0 / rate_hz
        self._next_broadcast_s = 0.0
        self._broadcasts = 0
        self._last_flag: LandingFlag | None = None
        self.channel = f"coopland-fast-{os.getpid()}-{next(_CHANNELS)}"
        self.codec = RoverLinkCodec()
        self._coordinator_args = (thresholds, list(uav_ids), landing_timeout_s, max_age_s)
        self.coordinator = RoverCoordinator(
            thresholds, uav_ids, landing_timeout_s, rover_max_age_s=max_age_s
        )
        self.restarts = 0
        self._down_until_s: float | None = None
        self._persisted: CoordinatorState | None = None
        self._rover_bus = can.Bus(
            interface="virtual", channel=self.channel, receive_own_messages=False
        )
        self._rover_assembler = FrameAssembler(max_age_s, self.codec)
        self._rover_seq = SequenceCounter(ROVER_SEQ_BITS)
        # Keys of this run only (what install.sh and keygen make for a real fleet).
        rover_key = signing_key(secrets.token_bytes(32))
        uav_keys = {uav_id: (secrets.token_bytes(32),) for uav_id in uav_ids}
        rover_link = SecureLink(
            LinkKeys(ROVER_ID, signing_key=rover_key, uav_keys=uav_keys),
            _Counter(),
            TRANSPORT,
            MAC_BYTES,
        )
        self._rover_sender = SecOcSender(rover_link)
        self._rover_receiver = SecOcReceiver(rover_link)
        signatures = SignatureCache()  # every UAV checks the same broadcast: verify it once
        streams = np.random.SeedSequence([seed, LINK_FAULT_STREAM]).spawn(2 * len(uav_ids))
        channels = [_FaultyChannel(self.faults, np.random.default_rng(s)) for s in streams]
        self._uavs = {
            uav_id: _UavEnd(
                uav_id,
                self._bus(),
                self.codec,
                max_age_s,
                channels[2 * i],
                channels[2 * i + 1],
                LinkKeys(
                    uav_id,
                    rover_public_keys=(rover_key.public_key(),),
                    uav_keys={uav_id: uav_keys[uav_id]},
                ),
                signatures,
            )
            for i, uav_id in enumerate(uav_ids)
        }
        self.stats = LinkStats()
        # Each companion's first status goes out as it starts, before the rover's first cycle:
        # the rover cannot act on it (it echoes no rover FV yet), but it lists the UAV in its
        # first signed cycle, so the UAVs take the rover's word from t = 0 (link_security).
        for uav_id in uav_ids:
            self.report(uav_id, UavPhase.WAITING, 0.0)

    def security_stats(self, uav_id: int | None = None) -> SecOcStats:
        """What the rover's (None) or a UAV's receiver refused, by reason (SPEC §5.5)."""
        if uav_id is None:
            return self._rover_receiver.stats
        return self._uavs[uav_id].receiver.stats

    def _bus(self) -> can.BusABC:
        return can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False)

    def tap(self) -> can.BusABC:
        """Another node on this run's bus (it hears every frame): a tool, or an attacker."""
        return self._bus()

    def stolen_keys(self, uav_id: int) -> LinkKeys:
        """What UAV ``uav_id``'s files give whoever takes them (its key, the rover's public key)."""
        return self._uavs[uav_id].sender.link.keys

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
        if self._restarting(now):
            _drain(self._rover_bus)  # nobody is listening while the daemon is down
            assert self._last_flag is not None
            return self._last_flag
        for end in self._uavs.values():  # late status frames due by now
            if not end.up.clean:
                for frame in end.up.pass_on([], now):
                    _send(end.bus, frame)
        for frame in _drain(self._rover_bus):
            for released in self._rover_receiver.feed(frame):
                message = self._rover_assembler.feed(released, now)
                if isinstance(message, UavStatus):
                    self.coordinator.on_status(message, now)
        window = None if self.route_window is None else self.route_window(now)
        self.coordinator.on_rover_state(rover, now, window)
        flag = self.coordinator.tick(now)
        if self.faults.rover_unsafe(now):
            flag = dataclasses.replace(flag, safe=False)  # the rover's emergency brake
        frames = self.codec.encode_flag(flag)
        frames += self.codec.encode_rover_state(rover, self._rover_seq.next())
        frames = self._rover_sender.secure(frames)
        for frame in frames:
            _send(self._rover_bus, frame)
        self._broadcasts += 1
        self.stats.frames_to_uavs += len(frames)
        self.coordinator.drain_events()  # the daemon logs these; fast mode has no log
        self._last_flag = flag
        return flag

    def _restarting(self, now_s: float) -> bool:
        """True while the daemon is down; its successor starts from the persisted schedule."""
        at = self.faults.rover_restart_at_s
        if at is not None and self.restarts == 0 and now_s >= at and self._last_flag is not None:
            self.restarts = 1
            self._down_until_s = at + ROVER_RESTART_DOWNTIME_S
            self._persisted = self.coordinator.snapshot()
        if self._down_until_s is None:
            return False
        if now_s < self._down_until_s:
            return True
        thresholds, ids, timeout, max_age = self._coordinator_args
        self.coordinator = RoverCoordinator(
            thresholds, ids, timeout, rover_max_age_s=max_age, restored=self._persisted
        )
        self._rover_assembler = FrameAssembler(max_age, self.codec)
        self._down_until_s = None
        return False

    # -- a UAV's side ----------------------------------------------------------------------

    def hear(self, uav_id: int, now_s: float) -> tuple[LandingFlag | None, RoverState | None]:
        """What this UAV's companion has heard and still trusts: flag and rover state, or None."""
        end = self._uavs[uav_id]
        # All a UAV acts on comes from the rover: with a clean channel, nothing new
        # can have arrived since the rover's last broadcast.
        if end.heard_broadcasts != self._broadcasts or not end.down.clean:
            end.heard_broadcasts = self._broadcasts
            frames = _drain(end.bus)
            if self.faults.link_silent(now_s):
                frames = []
            for frame in end.down.pass_on(frames, now_s):
                for released in end.receiver.feed(frame):
                    end.state.on_frame(released, now_s)
        return end.state.flag(now_s), end.state.rover_state(now_s)

    def report(self, uav_id: int, phase: UavPhase, now_s: float) -> None:
        end = self._uavs[uav_id]
        status = UavStatus(now_s, uav_id, phase, seq=end.status_seq.next())
        if self.faults.link_silent(now_s):
            return  # nothing crosses a silent link, either way
        frames = end.sender.secure([self.codec.encode_status(status)])
        for frame in end.up.pass_on(frames, now_s):
            _send(end.bus, frame)
        self.stats.frames_to_rover += len(frames)

    def report_phase(self, uav_id: int, phase: UavPhase, now_s: float) -> None:
        """The companion's status report: at ``rate_hz``, and at once when the phase changes."""
        end = self._uavs[uav_id]
        if phase is end.last_phase and now_s + 1e-9 < end.next_report_s:
            return
        end.last_phase = phase
        end.next_report_s = now_s + self.period_s
        self.report(uav_id, phase, now_s)

    def close(self) -> None:
        self._rover_bus.shutdown()
        for end in self._uavs.values():
            end.bus.shutdown()
