"""The rover's landing schedule as a pure state machine (paper §VI): inputs in, flag out.

Inputs are the rover's own motion (RoverState), the UAVs' status reports
(UavStatus) and the time, always on the caller's clock; the output each
cycle is the LandingFlag to broadcast. No I/O and no clock of its own, so the
daemon, the emulator (in process) and the tests drive the very same object.

Rules, each for a reason:

* safe comes from LandingSafetyPolicy, and only while the rover's state is
  fresh (received within ``rover_max_age_s``): a rover that cannot tell how
  it moves cannot promise it moves straight. After such a gap the policy
  starts over, so the motion must settle again before the flag comes back.
* the landing window (policy "route", ``rover_link.landing_window``) goes out with
  the flag, counted down from when the rover's state came in, so a flag sent a
  cycle later does not promise the same seconds again; no window, or a stale
  rover state, sends none (unknown).
* one UAV is cleared at a time, the head of the LandingQueue.
* the cleared UAV that reports LANDED holds the pad until it reports DONE —
  it has taken off *and* flown clear of the pad (the UAV judges that: it knows
  where it is and where the pad is); only then is the next cleared. Clearing
  the next one at TAKING_OFF would send it down through the climb-out of the
  one leaving (measured: 1.7 m separation on the paper's Fig. 10a). A UAV that reports LANDED
  without being cleared is on the pad all the same, so it is moved to the
  front: nobody is cleared onto an occupied pad.
* the cleared UAV goes to the back of the queue if it reports ABORTED, or if
  it has not landed after ``landing_timeout_s`` of *safe* flag: while the flag
  is unsafe it must hold, and that is not its fault.
* a UAV whose pilot has taken over (HANDED_OVER) leaves the queue: the
  companion no longer flies it, so clearing it would block the pad for
  ``landing_timeout_s`` for nobody. IDLE (running, not engaged) changes nothing.
* status reports repeat every cycle, so every rule acts on a change of state
  and repeating a report changes nothing.
* the operator engages UAVs (``engage``/``disengage``, the daemon's control
  socket); the flag carries who is engaged, nobody by default. A UAV that
  reports HANDED_OVER is disengaged: its pilot has it, and only a new engage
  gives it back to its companion.
* ``snapshot()`` is everything above that a restart must keep; a coordinator
  built with ``restored=`` carries on from it (``coordinator_state``). Reports
  that come in afterwards re-synchronise it through the same rules: a UAV that
  left the pad while the daemon was down reports DONE and is released, a UAV
  still descending keeps its clearance, and nobody who landed is cleared again.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from rover_link.coordinator_state import CoordinatorState
from rover_link.landing_policy import LandingSafetyPolicy, SafetyThresholds
from rover_link.landing_queue import LandingQueue
from rover_link.messages import LandingFlag, LandingWindow, RoverState, UavPhase, UavStatus


@dataclass(frozen=True, slots=True)
class QueueEvent:
    """Something the schedule did, for the log: ``what`` in a few words."""

    t_s: float
    uav_id: int
    what: str


class RoverCoordinator:
    def __init__(
        self,
        thresholds: SafetyThresholds,
        uav_ids: Iterable[int],
        landing_timeout_s: float,
        rover_max_age_s: float = 0.5,
        restored: CoordinatorState | None = None,
    ) -> None:
        ids = list(uav_ids)
        if len(set(ids)) != len(ids) or not ids:
            raise ValueError(f"uav_ids must be distinct and not empty: {ids}")
        if landing_timeout_s <= 0 or rover_max_age_s <= 0:
            raise ValueError("landing_timeout_s and rover_max_age_s must be > 0")
        self.thresholds = thresholds
        self.landing_timeout_s = landing_timeout_s
        self.rover_max_age_s = rover_max_age_s
        self.queue = LandingQueue(ids)
        self._known = frozenset(ids)
        self._policy = LandingSafetyPolicy(thresholds)
        self._rover: tuple[RoverState, float] | None = None
        self._window: LandingWindow | None = None
        self._policy_safe = False
        self._phase: dict[int, UavPhase] = {}
        self._on_pad: set[int] = set()
        self._engaged: set[int] = set()
        self._cleared: int | None = None
        self._cleared_safe_s = 0.0
        self._last_tick_s: float | None = None
        self._last_safe = False
        self._seq = 0
        self._events: list[QueueEvent] = []
        if restored is not None:
            self._restore(restored)

    def _restore(self, state: CoordinatorState) -> None:
        """Carry on from ``state``; ids the config no longer lists are dropped, new ones queued."""
        known = self._known

        def keep(ids: tuple[int, ...]) -> tuple[int, ...]:
            return tuple(u for u in ids if u in known)

        waiting = keep(state.waiting)
        new = sorted(known - set(state.uav_ids))
        self.queue = LandingQueue(sorted(known), (*waiting, *new), keep(state.landed_order))
        self._on_pad = set(keep(state.on_pad))
        self._engaged = set(keep(state.engaged))
        self._phase = {u: UavPhase(p) for u, p in state.phases if u in known}
        self._cleared = self.queue.cleared
        self._cleared_safe_s = state.cleared_safe_s if self._cleared in state.waiting[:1] else 0.0
        self._seq = state.seq
        if self._cleared is not None:
            self._event(0.0, self._cleared, "still cleared to land (schedule restored)")

    def snapshot(self) -> CoordinatorState:
        """What a restarted coordinator needs to carry on (see ``coordinator_state``)."""
        return CoordinatorState(
            uav_ids=tuple(sorted(self._known)),
            waiting=self.queue.order,
            landed_order=tuple(self.queue.landed_order),
            on_pad=tuple(sorted(self._on_pad)),
            phases=tuple(sorted((u, p.value) for u, p in self._phase.items())),
            engaged=tuple(sorted(self._engaged)),
            cleared_safe_s=self._cleared_safe_s,
            seq=self._seq,
        )

    # -- the operator ---------------------------------------------------------------------------

    @property
    def engaged(self) -> tuple[int, ...]:
        return tuple(sorted(self._engaged))

    def engage(self, uav_ids: Iterable[int], now_s: float) -> tuple[int, ...]:
        """Engage these UAVs (fleet engage, issue 12.1); ValueError names any id not queued."""
        ids = self._checked(uav_ids)
        for uav in ids:
            if uav not in self._engaged:
                self._engaged.add(uav)
                self._event(now_s, uav, "engaged by the operator")
        return self.engaged

    def disengage(self, uav_ids: Iterable[int], now_s: float) -> tuple[int, ...]:
        ids = self._checked(uav_ids)
        for uav in ids:
            if uav in self._engaged:
                self._engaged.discard(uav)
                self._event(now_s, uav, "disengaged by the operator")
        return self.engaged

    def _checked(self, uav_ids: Iterable[int]) -> list[int]:
        ids = list(uav_ids)
        unknown = [u for u in ids if u not in self._known]
        if unknown:
            raise ValueError(f"UAV ids {unknown} are not in [queue] uav_ids {sorted(self._known)}")
        return ids

    # -- inputs -------------------------------------------------------------------------------

    def on_rover_state(
        self, state: RoverState, now_s: float, window: LandingWindow | None = None
    ) -> None:
        """The rover's motion, received at ``now_s`` (the caller's clock), and the window
        its route leaves ahead of it (None: no route known)."""
        if not self._rover_fresh(now_s):
            self._policy = LandingSafetyPolicy(self.thresholds)
        self._rover = (state, now_s)
        self._window = window
        self._policy_safe = self._policy.update(state, window)

    def on_status(self, status: UavStatus, now_s: float) -> None:
        """A UAV's report, already in order and deduplicated by the codec."""
        uav = status.uav_id
        if uav not in self._known:
            self._event(now_s, uav, "status from a UAV not in [queue] uav_ids, ignored")
            return
        previous = self._phase.get(uav)
        self._phase[uav] = phase = status.phase
        if phase is UavPhase.HANDED_OVER and uav in self._engaged:
            self._engaged.discard(uav)
            self._event(now_s, uav, "handed over to its pilot: disengaged")
        if phase is UavPhase.LANDED and uav not in self._on_pad:
            self._on_pad.add(uav)
            self.queue.landed(uav)
            if self.queue.cleared == uav:
                self._event(now_s, uav, "landed")
            else:
                self.queue.move_to_front(uav)
                self._event(now_s, uav, "landed without clearance: holds the pad")
        elif phase is UavPhase.DONE and uav in self._on_pad:
            self._on_pad.discard(uav)
            self.queue.release(uav)
            self._event(now_s, uav, "left the pad")
        elif phase is UavPhase.DONE and uav in self.queue.order:
            self.queue.release(uav)
            self._event(now_s, uav, "done without landing: leaves the queue")
        elif phase is UavPhase.HANDED_OVER and uav in self.queue.order and uav not in self._on_pad:
            self.queue.release(uav)
            self._event(now_s, uav, "handed over to its pilot: leaves the queue")
        elif (
            phase is UavPhase.ABORTED
            and previous is not UavPhase.ABORTED
            and self.queue.cleared == uav
            and uav not in self._on_pad
        ):
            self.queue.send_to_back(uav)
            self._event(now_s, uav, "aborted: back of the queue")
        self._follow_clearance(now_s)

    # -- output -------------------------------------------------------------------------------

    def tick(self, now_s: float) -> LandingFlag:
        """The flag to broadcast now; call once per broadcast cycle."""
        cleared = self.queue.cleared
        if self._last_tick_s is not None and self._last_safe and cleared not in self._on_pad:
            self._cleared_safe_s += max(0.0, now_s - self._last_tick_s)
        self._last_tick_s = now_s
        if (
            cleared is not None
            and cleared not in self._on_pad
            and self._cleared_safe_s >= self.landing_timeout_s
        ):
            self.queue.send_to_back(cleared)
            self._event(now_s, cleared, "landing timeout: back of the queue")
            self._cleared = None  # re-clear even when it is the only one: the clock restarts
        self._follow_clearance(now_s)
        safe = self._policy_safe and self._rover_fresh(now_s)
        self._last_safe = safe
        self._seq += 1
        return LandingFlag(
            t_s=now_s,
            safe=safe,
            cleared_uav_id=self.queue.cleared,
            queue=self.queue.order,
            seq=self._seq,
            engaged_uav_ids=self.engaged,
            window=self._window_now(now_s),
        )

    def rover_state(self, now_s: float) -> RoverState | None:
        """The rover's latest state, or ``None`` when it is stale."""
        return self._rover[0] if self._rover is not None and self._rover_fresh(now_s) else None

    def drain_events(self) -> list[QueueEvent]:
        events, self._events = self._events, []
        return events

    # -- internals ----------------------------------------------------------------------------

    def _window_now(self, now_s: float) -> LandingWindow | None:
        """The window as of ``now_s``: what has elapsed since the rover's state is gone."""
        if self._window is None or self._rover is None or not self._rover_fresh(now_s):
            return None
        w, elapsed = self._window, max(0.0, now_s - self._rover[1])
        if elapsed == 0.0:
            return w
        return LandingWindow(
            max(0.0, w.straight_left_s - elapsed),
            max(0.0, w.next_straight_in_s - elapsed),
            w.next_straight_s,
        )

    def _rover_fresh(self, now_s: float) -> bool:
        return self._rover is not None and now_s - self._rover[1] <= self.rover_max_age_s

    def _follow_clearance(self, now_s: float) -> None:
        cleared = self.queue.cleared
        if cleared != self._cleared:
            self._cleared = cleared
            self._cleared_safe_s = 0.0
            if cleared is not None:
                self._event(now_s, cleared, "cleared to land")

    def _event(self, t_s: float, uav_id: int, what: str) -> None:
        self._events.append(QueueEvent(t_s, uav_id, what))
