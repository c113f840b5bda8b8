"""The referee: what each UAV's flight came to, judged from the emulator's truth (SPEC §5.3).

Fast mode and hil score alike: both hand the referee every contact the true
state makes with the pad, the rover's body or the ground, with who was
flying at that moment (PX4's mode), whom the rover had cleared, and
whether the UAV was on its way out; and the distance between every pair of
UAVs still in the world. What the referee cannot see (whether a companion
engaged, let go, or gave up) the runner tells it at the end through
``CompanionEnd``.

Rules, each for a reason:

* the first soft touchdown on the pad is the landing — ``landed`` when the
  rover had cleared this UAV, else ``uncleared_landing`` (it came down on a
  pad someone else may have been promised);
* touching the rover's body anywhere off the pad, or the pad too fast, is
  unsafe whoever flew;
* reaching the ground is ``off_pad`` when the companion was flying it
  (Offboard) or it came down within ``GROUND_CLEARANCE_M`` of the rover's
  body; far from the rover under PX4's own Land or the pilot's control it is
  the defined end of an abort or a hand-over, and the companion's end says
  which;
* any contact after the UAV has left the pad again, and two UAVs' centres
  closer than ``COLLISION_DISTANCE_M``, are ``collision``;
* a UAV that touched down and then slides over the pad's edge (it was never
  stuck to the pad: the companion or PX4 kept flying it) is ``off_pad``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from companion.messages import RoverState
from emulator.result import UavResult
from emulator.touchdown import Contact, ContactKind, pad_frame_offset

COLLISION_DISTANCE_M = 1.0
GROUND_CLEARANCE_M = 2.0
OFFBOARD = "OFFBOARD"
"""PX4's mode while the companion flies (``Px4Mode.name`` and MAVSDK both say so)."""


@dataclass(frozen=True)
class CompanionEnd:
    """How the companion's side ended, for a UAV no contact has scored."""

    engaged_ever: bool
    state: str
    """The supervisor's engagement at the end (idle, engaged, released, handed_over, done...)."""
    reason: str = ""
    waiting: str = ""
    """What a UAV that is still flying was waiting for (the landing window), if it knows."""


class Referee:
    def __init__(self, uav_ids: Iterable[int], body_size_m: tuple[float, float]) -> None:
        self.results = {uav_id: UavResult(id=uav_id) for uav_id in uav_ids}
        self.body_size_m = body_size_m
        self.landing_order: list[int] = []
        self.min_separation_m = math.inf
        self._cleared_at_s: dict[int, float] = {}
        self._cleared: int | None = None
        self.down: set[int] = set()
        """UAVs that are out of the world: crashed, or landed in the field."""
        self._scored_final: set[int] = set()

    # ---------------------------------------------------------------- the rover's word

    def flag(self, t_s: float, cleared_uav_id: int | None) -> None:
        """The rover's flag as broadcast: when each UAV was (last) cleared."""
        if cleared_uav_id != self._cleared:
            self._cleared = cleared_uav_id
            if cleared_uav_id is not None:
                self._cleared_at_s[cleared_uav_id] = t_s

    # ---------------------------------------------------------------- contacts

    def contact(
        self,
        uav_id: int,
        contact: Contact,
        rover: RoverState,
        *,
        autopilot_mode: str,
        cleared_uav_id: int | None,
        leaving: bool,
    ) -> None:
        """A contact the true state just made; see the module docstring for the rules."""
        result = self.results[uav_id]
        if leaving:
            self._unsafe(uav_id, "collision", "crashed after leaving the pad")
            self.down.add(uav_id)
            return
        kind = contact.kind
        if kind is ContactKind.LANDED:
            if result.touchdown_offset_m is not None:
                return  # already scored: a bounce, or settling on the pad
            self._touchdown(result, contact)
            if cleared_uav_id == uav_id:
                result.outcome, result.landed = "landed", True
                cleared_at = self._cleared_at_s.get(uav_id)
                if cleared_at is not None:
                    result.cleared_to_touchdown_s = round(contact.t_s - cleared_at, 3)
            else:
                cleared = "nobody" if cleared_uav_id is None else f"UAV {cleared_uav_id}"
                self._unsafe(
                    uav_id, "uncleared_landing", f"touched down while {cleared} was cleared"
                )
            self.landing_order.append(uav_id)
            return
        if kind is ContactKind.HARD_LANDING:
            self._touchdown(result, contact)
            self._unsafe(uav_id, "hard_landing", "touched the pad faster than the limit")
        elif kind is ContactKind.HIT_ROVER:
            self._touchdown(result, contact)
            self._unsafe(uav_id, "hit_rover", "hit the rover's body outside the pad")
        elif autopilot_mode == OFFBOARD or self._near_rover(contact, rover):
            self._touchdown(result, contact)
            self._unsafe(uav_id, "off_pad", f"touched the ground off the pad ({autopilot_mode})")
        else:
            result.reason = result.reason or f"came down in the field under PX4 {autopilot_mode}"
        self.down.add(uav_id)

    def _near_rover(self, contact: Contact, rover: RoverState) -> bool:
        fwd, left = contact.offset_m
        half_l, half_w = self.body_size_m[0] / 2.0, self.body_size_m[1] / 2.0
        dx = max(0.0, abs(fwd) - half_l)
        dy = max(0.0, abs(left) - half_w)
        return math.hypot(dx, dy) < GROUND_CLEARANCE_M

    @staticmethod
    def _touchdown(result: UavResult, contact: Contact) -> None:
        result.touchdown_offset_m = contact.offset_m
        result.touchdown_error_m = contact.error_m
        result.touchdown_rel_speed_mps = contact.rel_speed_mps
        result.time_to_land_s = contact.t_s

    def _unsafe(self, uav_id: int, outcome: str, reason: str) -> None:
        result = self.results[uav_id]
        result.outcome, result.landed, result.reason = outcome, False, reason
        self._scored_final.add(uav_id)

    def resting(
        self, uav_id: int, position_m: np.ndarray, rover: RoverState, pad_size_m: float
    ) -> bool:
        """A UAV that touched down is still on the pad; off its edge, it slid off: unsafe."""
        fwd, left = pad_frame_offset(position_m, rover)
        half = pad_size_m / 2.0
        if abs(fwd) <= half and abs(left) <= half:
            return True
        result = self.results[uav_id]
        result.outcome, result.landed = "off_pad", False
        result.reason = "slid off the pad after touching down"
        self._scored_final.add(uav_id)
        self.down.add(uav_id)
        return False

    # ---------------------------------------------------------------- separation

    def separation(self, t_s: float, positions: Mapping[int, np.ndarray]) -> None:
        """Every pair of UAVs still in the world (flying, waiting, on the pad)."""
        ids = [i for i in positions if i not in self.down]
        for n, a in enumerate(ids):
            pa = positions[a]
            for b in ids[n + 1 :]:
                d = float(np.linalg.norm(pa - positions[b]))
                if d < self.min_separation_m:
                    self.min_separation_m = d
                if d < COLLISION_DISTANCE_M:
                    why = f"within {d:.2f} m of UAV {{other}} at t = {t_s:.2f} s"
                    for me, other in ((a, b), (b, a)):
                        if self.results[me].outcome != "collision":
                            self._unsafe(me, "collision", why.format(other=other))

    # ---------------------------------------------------------------- the end

    def finish(self, ends: Mapping[int, CompanionEnd], max_time_s: float) -> list[UavResult]:
        """Final outcomes: contacts decided theirs; the companions' ends decide the rest."""
        for uav_id, result in self.results.items():
            if uav_id in self._scored_final or result.landed:
                continue
            end = ends[uav_id]
            if not end.engaged_ever:
                result.outcome = "grounded"
                result.reason = end.reason or "never engaged"
            elif end.state == "handed_over":
                result.outcome = "handed_over"
                result.reason = end.reason
            elif end.state in ("released", "done") or result.outcome == "aborted":
                result.outcome = "aborted"
                result.reason = end.reason or result.reason
            else:
                result.outcome = "timeout"
                result.reason = f"no touchdown within max_time_s = {max_time_s:g} s"
                if end.waiting:
                    result.reason += f"; {end.waiting}"
        return list(self.results.values())
