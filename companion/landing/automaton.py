"""The per-UAV hybrid automaton of the paper's Fig. 5a, and what follows touchdown.

HOVER_TRACK ↔ LAND is switched by the rover: LAND only while the rover says
landing is safe *and* this UAV is the one cleared; if either drops during the
descent the UAV goes back to HOVER_TRACK (climbing back to its station) —
unless it is already below ``commit_height_m`` over the pad, where turning
back is more dangerous than finishing. Touchdown (the autopilot's landed
state) ends LAND. With a goal, the UAV then waits, takes off and flies to it.

A lost target: a descent flown on a prediction older than
``lost_in_land_s`` goes back to HOVER_TRACK above ``final_height_m`` (the
cleared UAV then holds its height close behind the pad, where the
forward-tilted camera finds it again, and LAND resumes once it has a fresh
fix); below it the pad is expected to be out of view and the descent goes
on. No usable estimate for ``lost_abort_s`` aborts the landing: ABORTED holds
and climbs, and the reason says why.

The landing window (issue 15.4): a rover that knows its route says how much
straight road is left ahead (``LandingFlag.window``). Then, low (within half a
metre above ``window_floor_m``), a descent starts only where the straight road
left covers the rest of it (``descent_time_s`` + ``window_start_margin_s``);
below the floor it goes around, above ``commit_height_m``, the moment it no
longer does
(LANDING_WINDOW_CLOSING): a UAV descending into a corner it cannot follow
slid off the pad or met the rover's body. Above the floor any stretch carries
the descent part of the way (the cleared UAV holds its height close behind the
pad through the corner), so short stretches still bring it down. A route whose
stretches are all too short for the last metre ends in ABORTED after
``no_window_abort_s`` (NO_LANDING_WINDOW), saying so, instead of waiting to a
timeout. No window (an older rover, no route): all of this is off, and the
automaton does exactly what it did before.

Escalation that ends (``companion.safety.fault_table``): waiting never lasts
for ever. No flag from the rover for ``rover_silent_abort_s``, a rover that
says "unsafe" without a break for ``rover_unsafe_abort_s``, or
``max_wait_s`` without a touchdown also end in ABORTED, whose way out is the
rally point and PX4 Land (the pipeline flies there, the supervisor lands).
Each abort records its ``abort_condition``, the fault table's row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.messages import (
    FlightMode,
    LandingFlag,
    ModeTransition,
    TargetEstimate,
    VehicleTelemetry,
)
from companion.safety.fault_table import Condition


@dataclass(frozen=True)
class AutomatonConfig:
    commit_height_m: float = 0.5
    wait_after_landing_s: float = 2.0
    has_goal: bool = False
    lost_in_land_s: float = 0.6
    final_height_m: float = 0.5
    resume_fix_age_s: float = 0.1
    lost_abort_s: float = 10.0
    rover_silent_abort_s: float = 15.0
    rover_unsafe_abort_s: float = 120.0
    max_wait_s: float = 600.0
    touch_height_m: float = 0.3
    """Below this estimated height, a descent that has stopped is resting on the pad."""
    touch_rest_mps: float = 0.15
    """The band of vertical speed that reads as stopped: three times the field profile's
    velocity bias (0.05 m/s, SPEC §5.6). At 0.1 a UAV standing on the pad whose autopilot
    read +0.1 m/s was never resting (Fig. 6e, field, seed 7): it flew its descent on against
    the pad, its thrust over the ground effect lifted it off in hops, and the corner slid it
    off (``off_pad``). A float read as a rest is caught by the spool-down
    (``PipelineConfig.spool_catch_mps``), a climb by ``touch_rise_mps``."""
    touch_rest_s: float = 0.2
    touch_rest_again_s: float = 1.0
    """After a sensed touchdown that climbed, the next one must rest this long (PX4's own
    LNDMC_TRIG_TIME): the stop at the top of that climb lasts a moment (the staircase at
    5 m/s, seed 16: spooled down 0.2 m up as a corner began, off_pad at 2 m/s), a UAV
    floating in ground effect stays (the road at 7 m/s, seed 11: waiting for PX4's word
    alone, it floated 5 cm up for 5 s, drifted off blind and met the rover's body)."""
    touch_rest_filter_s: float = 0.1
    """The vertical speed the rest test reads is low-passed with this time constant. The
    autopilot's velocity has 0.05 m/s of white noise and as much bias (SPEC §5.6): sample by
    sample, a UAV standing on the pad read below −0.1 m/s every few cycles, the 0.2 s never
    passed, and it flew on against the pad until a corner slid it off (the field campaign's
    staircase at 5 m/s, seed 10)."""
    miss_radius_m: float = 0.45
    """Low in the descent, the pad predicted farther than this: go around (the pad is 1 m²)."""
    miss_lookahead_s: float = 0.3
    touch_rise_mps: float = 0.1
    touch_rise_s: float = 0.1
    """Climbing faster than this before PX4's land detector speaks: the sensed touchdown
    was a float in ground effect, and the descent is flown again. For ``touch_rise_s``: a
    bounce off the pad at the contact is not a climb."""
    window_floor_m: float = 1.0
    """With a known landing window: below this a descent needs the window to cover it."""
    window_on_pad_s: float = 0.5
    """After the touchdown the motors spool down (``PipelineConfig.spool_down_s``, 1 s)
    while the pad carries the UAV: the road must stay straight for the first of it too.
    Found by the campaign's staircase (5 m/s, 2 m/s gusts, seed 17): a touchdown 0.4 s
    before a corner met the pad turning under the spooling-down UAV at 1.26 m/s
    (hard_landing). The whole second cost a third of the landings at 5 m/s (4 s legs)."""
    window_start_margin_s: float = 0.5
    """Straight road beyond that a start needs: the descent behind the cone (it sinks
    only as the UAV closes in), a late flag."""
    window_touchdown_mps: float = 0.35
    window_speed_per_height_per_s: float = 0.35
    """The descent's speed law, as the controller's vertical reference flies it
    (``companion.control.vertical_reference.DescentLimits``; the pipeline copies them)."""
    window_go_around_s: float = 1.0
    """With a known window, how long a go-around climbs before a descent may start again."""
    window_hold_height_m: float = 1.0
    """The lowest a cleared UAV waits out a corner (``CloseTrack.min_height_m``)."""
    no_window_abort_s: float = 20.0


def descent_time_s(height_m: float, cfg: AutomatonConfig) -> float:
    """Seconds from ``height_m`` to the pad at the vertical reference's speed law, and the
    spool-down on it (``window_on_pad_s``): the straight road a landing from there needs.

    dh/dt = −(v₀ + k·h) integrates to t = ln(1 + k·h/v₀)/k; its 2 m/s cap is ignored,
    which only overestimates (from 1 m: 1.98 s, 2.98 s with the spool-down).
    """
    v0, k = cfg.window_touchdown_mps, cfg.window_speed_per_height_per_s
    return math.log1p(k * max(0.0, height_m) / v0) / k + cfg.window_on_pad_s


def _since(started_s: float | None, active: bool, t_s: float) -> float | None:
    """When a condition that is ``active`` now began (None once it is over)."""
    if not active:
        return None
    return t_s if started_s is None else started_s


class LandingAutomaton:
    def __init__(self, uav_id: int, config: AutomatonConfig) -> None:
        self.uav_id = uav_id
        self.config = config
        self.mode = FlightMode.HOVER_TRACK
        self._landed_at_s: float | None = None
        self._tracking_since_s: float | None = None
        self._lost_since_s: float | None = None
        self._silent_since_s: float | None = None
        self._unsafe_since_s: float | None = None
        self._started_s: float | None = None
        self._rest_since_s: float | None = None
        self._rise_since_s: float | None = None
        self._vz_mps: float | None = None
        self._rest_unconfirmed = False
        """A sensed touchdown of this descent climbed: the next must rest longer."""
        self._vz_t_s = 0.0
        self._no_window_since_s: float | None = None
        self._longest_window_s = 0.0
        self.window_go_arounds = 0
        self._went_around_s: float | None = None
        self.window_note = ""
        """Why a UAV with a known window is still waiting, for a result that did not land."""
        self.abort_reason = ""
        self.abort_condition: Condition | None = None

    def _switch(self, t_s: float, to_mode: FlightMode, reason: str) -> ModeTransition:
        transition = ModeTransition(t_s, self.uav_id, self.mode, to_mode, reason)
        self.mode = to_mode
        return transition

    def cleared_to_land(self, flag: LandingFlag | None) -> bool:
        return flag is not None and flag.safe and flag.cleared_uav_id == self.uav_id

    def update(
        self,
        telemetry: VehicleTelemetry,
        flag: LandingFlag | None,
        estimate: TargetEstimate | None,
        may_descend: bool = True,
    ) -> ModeTransition | None:
        """Advance on one control cycle's inputs; returns the switch if one happened.

        ``may_descend`` False holds a cleared UAV in HOVER_TRACK: it is still flying
        an intercept to its station (``companion.approach``), and a descent started
        there would be given up as soon as the pad left the camera's view.
        """
        t_s, mode = telemetry.t_s, self.mode
        cfg = self.config
        self._filter_vz(t_s, telemetry.velocity_mps[2])
        if self._started_s is None:
            self._started_s = t_s
        tracking = estimate is not None and (estimate.valid or estimate.rover_held)
        if mode in (FlightMode.HOVER_TRACK, FlightMode.LAND) and not telemetry.landed:
            escalation = self._escalation(t_s, tracking, flag)
            if escalation is not None:
                self.abort_condition, self.abort_reason = escalation
                return self._switch(t_s, FlightMode.ABORTED, self.abort_reason)
        if mode is FlightMode.HOVER_TRACK:
            fresh = estimate is not None and estimate.fix_age_s <= cfg.resume_fix_age_s
            if self.cleared_to_land(flag) and tracking and fresh and may_descend:
                height = -estimate.rel_position_m[2] if estimate is not None else float("inf")
                if self._window_allows_start(flag, height, t_s):
                    self._rest_unconfirmed = False
                    return self._switch(t_s, FlightMode.LAND, "rover: safe and cleared")
        elif mode is FlightMode.LAND:
            height = -estimate.rel_position_m[2] if estimate is not None else float("inf")
            resting = self._resting(t_s, height)
            if telemetry.landed or resting:
                # The wait on the pad counts from PX4's own land detector: until it
                # speaks the vehicle is armed and flying as PX4 sees it (it disarms
                # after its COM_DISARM_LAND), and a take-off then would skip the arming.
                self._landed_at_s = t_s if telemetry.landed else None
                reason = (
                    "touchdown" if telemetry.landed else "touchdown: the descent stopped on the pad"
                )
                return self._switch(t_s, FlightMode.LANDED, reason)
            if self._missing_the_pad(telemetry, estimate, height):
                if flag is not None and flag.window is not None:
                    self._went_around_s = t_s
                return self._switch(t_s, FlightMode.HOVER_TRACK, "abort: missing the pad")
            stale = estimate is None or estimate.fix_age_s > cfg.lost_in_land_s
            if stale and height > cfg.final_height_m:
                return self._switch(t_s, FlightMode.HOVER_TRACK, "abort: target lost")
            if self._window_closing(flag, height):
                self.window_go_arounds += 1
                self._went_around_s = t_s
                return self._switch(
                    t_s, FlightMode.HOVER_TRACK, "abort: the straight road ends before the descent"
                )
            if not self.cleared_to_land(flag) and height > self.config.commit_height_m:
                reason = "rover: unsafe" if flag is not None and not flag.safe else "not cleared"
                if flag is not None and flag.window is not None and not flag.safe:
                    # Each leg too short to bring it down from up here: say so, for a
                    # result that ends without a landing (the staircase at 6 m/s).
                    self.window_note = (
                        f"at {t_s:.1f} s: the straight stretch ended with the descent "
                        f"{height:.1f} m up; the next, {flag.window.next_straight_s:.1f} s "
                        f"long, in {flag.window.next_straight_in_s:.1f} s"
                    )
                return self._switch(t_s, FlightMode.HOVER_TRACK, f"abort: {reason}")
        elif mode is FlightMode.LANDED:
            if self._landed_at_s is None and telemetry.landed:
                self._landed_at_s = t_s
            if self._sensed_touchdown_failed(telemetry):
                self._rest_since_s = self._rise_since_s = None
                self._rest_unconfirmed = True
                return self._switch(t_s, FlightMode.LAND, "touchdown not confirmed: climbing")
            landed_at = self._landed_at_s
            if (
                self.config.has_goal
                and landed_at is not None
                and t_s - landed_at >= self.config.wait_after_landing_s
            ):
                return self._switch(t_s, FlightMode.TAKEOFF, "waited on the pad")
        return None

    def _window_allows_start(self, flag: LandingFlag | None, height_m: float, t_s: float) -> bool:
        """May a descent start from ``height_m``? Always without a window, and above the
        floor (with half a metre's hysteresis, so a UAV held at the floor does not
        start and stop every cycle); low, only where the straight road left covers it."""
        window = flag.window if flag is not None else None
        cfg = self.config
        if window is None or height_m > cfg.window_floor_m + 0.5:
            return True
        went_around = self._went_around_s
        if went_around is not None and t_s - went_around < cfg.window_go_around_s:
            # A go-around is flown for a while before the next start: straight back into
            # LAND a cycle later, a UAV sinking 0.5 m behind the pad met the rover's body
            # there (the campaign's staircase, 5 m/s, 2 m/s gusts, seed 8).
            self.window_note = f"at {t_s:.1f} s: climbing back to the close track after a go-around"
            return False
        need = descent_time_s(height_m, cfg) + cfg.window_start_margin_s
        if window.straight_left_s >= need:
            return True
        self.window_note = (
            f"at {t_s:.1f} s: waiting close for a straight stretch: "
            f"{window.straight_left_s:.1f} s left, "
            f"{need:.1f} s needed from {height_m:.1f} m; the next, "
            f"{window.next_straight_s:.1f} s long, in {window.next_straight_in_s:.1f} s"
        )
        return False

    def _window_closing(self, flag: LandingFlag | None, height_m: float) -> bool:
        """Low in a descent the straight road left no longer covers: go around (climb to the
        close track) rather than descend into the corner. Below the commit height it
        finishes, as for any other reason."""
        window = flag.window if flag is not None else None
        cfg = self.config
        if window is None or not cfg.commit_height_m < height_m <= cfg.window_floor_m:
            return False
        if window.straight_left_s >= descent_time_s(height_m, cfg):
            return False
        self.window_note = (
            f"went around {self.window_go_arounds + 1} time(s): the straight road ended "
            f"{descent_time_s(height_m, cfg) - window.straight_left_s:.1f} s before the "
            f"descent from {height_m:.1f} m would have"
        )
        return True

    def _best_window_s(self, flag: LandingFlag | None) -> float | None:
        """The longest stretch the route offers now: the one the rover is on (while it says
        safe) or the next. None where the window is unknown."""
        window = flag.window if flag is not None else None
        if window is None:
            return None
        current = window.straight_left_s if flag is not None and flag.safe else 0.0
        return max(current, window.next_straight_s)

    def _filter_vz(self, t_s: float, vz_mps: float) -> None:
        """The low-passed vertical speed of ``touch_rest_filter_s``."""
        if self._vz_mps is None or t_s <= self._vz_t_s:
            self._vz_mps, self._vz_t_s = vz_mps, t_s
            return
        alpha = min(1.0, (t_s - self._vz_t_s) / self.config.touch_rest_filter_s)
        self._vz_mps += alpha * (vz_mps - self._vz_mps)
        self._vz_t_s = t_s

    def _resting(self, t_s: float, height_m: float) -> bool:
        """The descent has stopped low over the pad: the UAV rests on it, spool down.

        PX4's land detector takes about a second (LNDMC_TRIG_TIME) to say so; until
        then a companion still flying its descent pushes against the pad, and a
        thrust spike (a height estimate reading low, ground effect) lifts it off
        the pad's friction — seen in the field profile: the pad drove away under
        it. A descent commanded at the touchdown speed that has stopped (vertical
        speed within ±``touch_rest_mps``, low-passed, for ``touch_rest_s``) below
        ``touch_height_m`` is the contact; the pipeline then idles the motors. Not
        asked: that the pad moves with it. Over a rover turning under it a UAV that
        keeps flying its descent slid off the pad (Fig. 6e, field), one that idles
        met it 1 m/s too fast (the campaign's staircase at 4 m/s): neither is safe,
        and the cure is not descending into such a turn (issue 15.4).
        """
        cfg = self.config
        vz = self._vz_mps if self._vz_mps is not None else 0.0
        # Stopped, not rising: the top of a bounce or a float's lift-off is no rest (the
        # field campaign's road at 3 m/s, seed 14: sensed while rising 5 → 11 cm).
        stopped = height_m < cfg.touch_height_m and abs(vz) < cfg.touch_rest_mps
        self._rest_since_s = _since(self._rest_since_s, stopped, t_s)
        rest_s = cfg.touch_rest_again_s if self._rest_unconfirmed else cfg.touch_rest_s
        return self._rest_since_s is not None and t_s - self._rest_since_s >= rest_s

    def _missing_the_pad(
        self, telemetry: VehicleTelemetry, estimate: TargetEstimate | None, height_m: float
    ) -> bool:
        """Low over the pad, where the descent is otherwise finished, it will touch down off it.

        Below ``commit_height_m`` nothing else turns a descent back (a flag that drops, a
        pad that leaves the camera's view): right for a UAV over the pad, and how the field
        campaign's staircase corners (4–6 m/s, the rover turning faster than a 35° tilt
        can follow) ended with UAVs on the rover's body beside the pad or on the ground
        beside the rover, 2–3 m out, still in Offboard. Where the pad will be in
        ``miss_lookahead_s`` (the estimate's relative motion) more than ``miss_radius_m``
        from the UAV, it goes around: back to HOVER_TRACK, which climbs to the close track.
        Only while it still sinks: a UAV that has stopped may be on the pad already (the
        estimate's height is off by a decimetre or two in the field), and lifting it off
        there is worse than anything the pad's edge does.
        """
        cfg = self.config
        sinking = telemetry.velocity_mps[2] < -cfg.touch_rest_mps
        if estimate is None or height_m > cfg.commit_height_m or not sinking:
            return False
        (px, py, _), (vx, vy, _) = estimate.rel_position_m, estimate.rel_velocity_mps
        ahead = cfg.miss_lookahead_s
        return math.hypot(px + vx * ahead, py + vy * ahead) > cfg.miss_radius_m

    def _sensed_touchdown_failed(self, telemetry: VehicleTelemetry) -> bool:
        """The motors are spooling down on a touchdown PX4 has not confirmed, and it climbs.

        Found by the field campaign (2 m/s gusts, 4 m/s rover): a UAV floating 4–7 cm
        over the pad in ground effect read as resting; spooling down from its last
        thrust it first rose 0.1 m, then fell onto the pad at 1.0 m/s (hard_landing).
        """
        cfg = self.config
        rising = (
            not telemetry.landed
            and self._landed_at_s is None
            and telemetry.velocity_mps[2] > cfg.touch_rise_mps
        )
        self._rise_since_s = _since(self._rise_since_s, rising, telemetry.t_s)
        return self._rise_since_s is not None and telemetry.t_s - self._rise_since_s >= (
            cfg.touch_rise_s
        )

    def _escalation(
        self, t_s: float, tracking: bool, flag: LandingFlag | None
    ) -> tuple[Condition, str] | None:
        """The reason waiting has to end now, if any; each timer counts from its first cycle.

        On whatever clock the caller runs: emulator time, or a service's monotonic clock.
        """
        cfg = self.config
        self._lost_since_s = _since(self._lost_since_s, not tracking, t_s)
        self._silent_since_s = _since(self._silent_since_s, flag is None, t_s)
        self._unsafe_since_s = _since(self._unsafe_since_s, flag is not None and not flag.safe, t_s)
        # NO_LANDING_WINDOW: no stretch the last metre (from the close track) fits in.
        best = self._best_window_s(flag)
        need = descent_time_s(cfg.window_hold_height_m, cfg) + cfg.window_start_margin_s
        no_window = best is not None and best < need
        if no_window and best is not None:
            started = self._no_window_since_s is None
            self._longest_window_s = best if started else max(self._longest_window_s, best)
        self._no_window_since_s = _since(self._no_window_since_s, no_window, t_s)
        assert self._started_s is not None
        if self._lost_since_s is not None and t_s - self._lost_since_s >= cfg.lost_abort_s:
            return Condition.TARGET_LOST_LONG, f"target lost for {cfg.lost_abort_s:g} s"
        if (
            self._silent_since_s is not None
            and t_s - self._silent_since_s >= cfg.rover_silent_abort_s
        ):
            return (
                Condition.ROVER_LINK_SILENT_LONG,
                f"no word from the rover for {cfg.rover_silent_abort_s:g} s",
            )
        if (
            self._unsafe_since_s is not None
            and t_s - self._unsafe_since_s >= cfg.rover_unsafe_abort_s
        ):
            return (
                Condition.ROVER_UNSAFE_LONG,
                f"rover unsafe for {cfg.rover_unsafe_abort_s:g} s",
            )
        if (
            self._no_window_since_s is not None
            and t_s - self._no_window_since_s >= cfg.no_window_abort_s
        ):
            return (
                Condition.NO_LANDING_WINDOW,
                f"no landing window for {cfg.no_window_abort_s:g} s: the rover's straight "
                f"stretches last at most {self._longest_window_s:.1f} s, the last "
                f"{cfg.window_hold_height_m:g} m of descent needs {need:.1f} s",
            )
        if t_s - self._started_s >= cfg.max_wait_s:
            return Condition.WAITED_TOO_LONG, f"no landing within {cfg.max_wait_s:g} s"
        return None

    def reach_goal(self, t_s: float) -> ModeTransition | None:
        """The take-off climb is done: head for the goal."""
        if self.mode is FlightMode.TAKEOFF:
            return self._switch(t_s, FlightMode.GOAL, "take-off complete")
        return None
