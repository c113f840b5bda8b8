"""Who flies the vehicle: the companion's engage / let-go state machine and its failsafes.

The pilot is in charge. The service starts IDLE and commands nothing; it
flies only after an explicit engage, and each way out is one row of
``fault_table``:

* **Engage by RC** (PX4's convention for companions, on by default): while
  the vehicle is airborne in a mode of the pilot's, the companion streams a
  level hover setpoint ("priming"), so PX4 accepts the pilot's switch to
  Offboard; seeing PX4 enter Offboard while priming is the engage. Nothing is
  primed while PX4 already shows Offboard (a restart after a crash: PX4's
  offboard-loss failsafe must take the vehicle, not a fresh stream), nor
  after the pilot has taken over.
* **Engage by the rover** (fleets; off by default): the rover's operator adds
  this UAV to ``LandingFlag.engaged_uav_ids``; only the id *appearing* while
  this supervisor watches counts, so a restarted companion does not engage
  on a flag it finds already set. The companion then asks PX4 for Offboard.
* **Never on the ground**: the companion never arms or takes off to start a
  flight; the only arming it does is the take-off from the pad inside an
  engaged mission.
* **Let go for good** (HANDED_OVER): PX4 leaves Offboard for a mode the
  companion did not ask for — the pilot's RC, or one of PX4's own
  failsafes. From then on nothing is sent: no setpoint, no mode, no arm
  command, not even on shutdown; only a new engage by the rover changes it.
* **Hand to PX4** (RELEASED): when the companion can no longer fly well it
  asks PX4 for Hold (telemetry stale, pipeline stalled too long, a geofence
  breach, a failed setpoint) or Land (at the rally point after an abort).
  ``offboard.stop()`` stops MAVSDK's re-sending at once, so even a lost
  request ends in PX4's own offboard-loss failsafe, never in a stale
  setpoint flown for ever.

``tick`` is called on every control cycle and on an independent timer; it
returns what to send and which autopilot command to issue, and the caller
reports each command's result through ``command_done``. The caller owns the
clock and the I/O, so fast mode (simulated clock, in-process autopilot) and
the service (MAVSDK, real time) drive this same object.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from companion.messages import (
    FlightMode,
    LandingFlag,
    TargetEstimate,
    UavPhase,
    Vec3,
    VehicleTelemetry,
)
from companion.safety.fault_table import Condition
from companion.safety.geofence import GeofenceConfig, check_geofence
from companion.safety.watchdog import Ages, ApplicationWatchdog, SafetyAction, WatchdogConfig

OFFBOARD = "OFFBOARD"


class Engagement(enum.Enum):
    IDLE = "idle"
    ENGAGING = "engaging"
    ENGAGED = "engaged"
    RELEASED = "released"
    HANDED_OVER = "handed_over"
    DONE = "done"


class Send(enum.Enum):
    NOTHING = "nothing"
    PRIME = "prime"
    """A level hover setpoint on the current heading: lets the pilot switch to Offboard."""
    PIPELINE = "pipeline"
    """The landing pipeline's setpoint (idle thrust where it has none: on the pad)."""
    HOLD_CLIMB = "hold_climb"
    """The watchdog's level, slightly-above-hover setpoint (idle thrust on the pad)."""


class Command(enum.Enum):
    OFFBOARD = "offboard"
    HOLD = "hold"
    LAND = "land"
    ARM = "arm"
    DISARM = "disarm"


@dataclass(frozen=True)
class EngageConfig:
    """Which engages the service accepts; the default is the conservative one: the pilot's RC."""

    rc: bool = True
    rover: bool = False


@dataclass(frozen=True)
class SupervisorConfig:
    uav_id: int
    engage: EngageConfig = field(default_factory=EngageConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    geofence: GeofenceConfig = field(default_factory=GeofenceConfig)
    goal_m: Vec3 | None = None
    goal_radius_m: float = 1.0
    rally_radius_m: float = 2.0
    rally_timeout_s: float = 60.0
    """Flying to the rally point longer than this: PX4 Land where the UAV is."""
    disarm_after_landed_s: float = 5.0
    """PX4 disarms ~2 s after touchdown by itself (COM_DISARM_LAND); if not, the companion does."""
    offboard_confirm_s: float = 3.0
    """After PX4 acknowledged Offboard, its heartbeat must show it within this (MAVSDK's 3 s)."""


@dataclass(frozen=True)
class MissionView:
    """What the landing pipeline said on its last cycle."""

    mode: FlightMode
    estimate: TargetEstimate | None = None
    rally_m: Vec3 | None = None
    abort_reason: str = ""
    abort_condition: Condition | None = None


@dataclass(frozen=True)
class Intent:
    send: Send
    command: Command | None = None
    event: str | None = None
    """One log line when something changed (or a command is due), else None."""


@dataclass(frozen=True)
class Reason:
    condition: Condition | None
    text: str


def known_mode(telemetry: VehicleTelemetry) -> str | None:
    """PX4's mode, or None while no autopilot has reported one (MAVSDK says UNKNOWN)."""
    mode = telemetry.flight_mode
    return None if mode in ("", "UNKNOWN") else mode


def _airborne(telemetry: VehicleTelemetry) -> bool:
    return telemetry.armed and not telemetry.landed


class FlightSupervisor:
    def __init__(self, config: SupervisorConfig) -> None:
        self.config = config
        self.watchdog = ApplicationWatchdog(config.watchdog)
        self.engagement = Engagement.IDLE
        self.reason = Reason(Condition.NOT_ENGAGED, "not engaged: waiting for the pilot or rover")
        self.engagements = 0
        """Counts entries into ENGAGED: each one starts a fresh landing pipeline."""
        self.engaged_by = ""
        self._seen_mode: str | None = None
        self._primed = False
        self._rover_engaged: bool | None = None
        self._pending: Command | None = None
        self._due: Command | None = None
        self._requested_at_s: float | None = None
        self._offboard_acked_at_s: float | None = None
        self._landed_since_s: float | None = None
        self._aborted_since_s: float | None = None
        self._disarm_tried = False
        self._holding = False
        self.last_telemetry: VehicleTelemetry | None = None
        self.events: list[str] = []

    # ------------------------------------------------------------------ state

    @property
    def flying(self) -> bool:
        """The companion is commanding the vehicle (ENGAGED or asking for Offboard)."""
        return self.engagement in (Engagement.ENGAGED, Engagement.ENGAGING)

    def phase(self, mission_phase: UavPhase) -> UavPhase:
        """What the rover is told, given the pipeline's own phase."""
        state = self.engagement
        if state in (Engagement.IDLE, Engagement.ENGAGING):
            return UavPhase.IDLE
        if state is Engagement.HANDED_OVER:
            return UavPhase.HANDED_OVER
        if state is Engagement.RELEASED:
            # On the pad it still holds the pad; anywhere else it is out of the schedule.
            return UavPhase.LANDED if mission_phase is UavPhase.LANDED else UavPhase.HANDED_OVER
        return mission_phase

    def _enter(self, state: Engagement, condition: Condition | None, text: str) -> str:
        self.engagement = state
        self.reason = Reason(condition, text)
        self._primed = False
        event = f"{state.value}: {text}"
        self.events.append(event)
        return event

    # ------------------------------------------------------------------ the tick

    def tick(
        self,
        now_s: float,
        telemetry: VehicleTelemetry | None,
        ages: Ages,
        mission: MissionView | None = None,
        flag: LandingFlag | None = None,
    ) -> Intent:
        """What to send now and which command to issue; call every control cycle."""
        rover_edge = self._rover_engage_edge(flag)
        fresh = telemetry is not None and not self._stale(ages)
        if telemetry is not None:
            self.last_telemetry = telemetry
        mode = known_mode(telemetry) if fresh and telemetry is not None else None
        previous_mode = self._seen_mode
        if mode is not None:
            self._seen_mode = mode
        state = self.engagement
        if state is Engagement.ENGAGED:
            return self._engaged(now_s, telemetry if fresh else None, ages, mission, previous_mode)
        if state is Engagement.ENGAGING:
            return self._engaging(now_s, telemetry if fresh else None, mode)
        # IDLE, RELEASED, HANDED_OVER, DONE: the companion commands nothing.
        if rover_edge:
            return self._rover_engage(now_s, telemetry if fresh else None)
        if not fresh or telemetry is None:
            return Intent(Send.NOTHING)
        if (
            self._primed
            and mode == OFFBOARD
            and previous_mode not in (None, OFFBOARD)
            and _airborne(telemetry)
        ):
            self.engagements += 1
            self.engaged_by = "rc"
            return Intent(
                Send.PIPELINE,
                event=self._enter(
                    Engagement.ENGAGED, None, "engaged by the pilot's switch to Offboard"
                ),
            )
        # Never prime into an unknown mode: PX4 might be in Offboard and fly the stream.
        self._primed = (
            self.config.engage.rc
            and state is not Engagement.HANDED_OVER
            and _airborne(telemetry)
            and mode is not None
            and mode != OFFBOARD
        )
        return Intent(Send.PRIME if self._primed else Send.NOTHING)

    def _stale(self, ages: Ages) -> bool:
        age = ages.telemetry_s
        return age is None or age > self.config.watchdog.max_telemetry_age_s

    def _rover_engage_edge(self, flag: LandingFlag | None) -> bool:
        if flag is None:
            return False  # a silent link is no information: neither an engage nor a release
        present = self.config.uav_id in flag.engaged_uav_ids
        before, self._rover_engaged = self._rover_engaged, present
        return self.config.engage.rover and before is False and present

    def _rover_engage(self, now_s: float, telemetry: VehicleTelemetry | None) -> Intent:
        if telemetry is None:
            event = "rover engage ignored: no fresh telemetry"
        elif not _airborne(telemetry):
            event = "rover engage refused: the vehicle is on the ground (the pilot takes off)"
        else:
            self.engaged_by = "rover"
            self._requested_at_s = now_s
            self._offboard_acked_at_s = None
            self._pending = Command.OFFBOARD
            event = self._enter(
                Engagement.ENGAGING, None, "engaged by the rover: asking for Offboard"
            )
            self._primed = True
            return Intent(Send.PRIME, Command.OFFBOARD, event)
        self.events.append(event)
        return Intent(Send.NOTHING, event=event)

    def _engaging(
        self, now_s: float, telemetry: VehicleTelemetry | None, mode: str | None
    ) -> Intent:
        if telemetry is None:
            return Intent(Send.NOTHING)
        if mode == OFFBOARD and self._offboard_acked_at_s is not None:
            self.engagements += 1
            return Intent(
                Send.PIPELINE,
                event=self._enter(Engagement.ENGAGED, None, "PX4 in Offboard: flying"),
            )
        acked = self._offboard_acked_at_s
        if acked is not None and now_s - acked > self.config.offboard_confirm_s:
            return Intent(
                Send.NOTHING,
                event=self._enter(
                    Engagement.IDLE,
                    Condition.OFFBOARD_REFUSED,
                    f"PX4 acknowledged Offboard but stayed in {mode or 'an unknown mode'}",
                ),
            )
        return Intent(Send.PRIME)

    def _engaged(
        self,
        now_s: float,
        telemetry: VehicleTelemetry | None,
        ages: Ages,
        mission: MissionView | None,
        previous_mode: str | None,
    ) -> Intent:
        if telemetry is None:
            age = ages.telemetry_s
            text = "telemetry lost" if age is None else f"telemetry stale ({age:.2f} s old)"
            return self._release(Command.HOLD, Condition.TELEMETRY_LOST, f"{text}: PX4 Hold")
        mode = known_mode(telemetry)
        if mode is not None and mode != OFFBOARD:
            return Intent(
                Send.NOTHING,
                event=self._enter(
                    Engagement.HANDED_OVER,
                    Condition.PILOT_TAKEOVER,
                    f"PX4 switched to {mode} (pilot or PX4 failsafe): let go for good",
                ),
            )
        verdict = self.watchdog.assess(now_s, ages)
        if verdict.action is SafetyAction.AUTOPILOT_HOLD:
            return self._release(
                Command.HOLD, Condition.PIPELINE_STALLED_LONG, f"{verdict.reason}: PX4 Hold"
            )
        if verdict.action is SafetyAction.HOLD_CLIMB:
            event = None if self._holding else f"hold and climb: {verdict.reason}"
            self._holding = True
            return Intent(Send.HOLD_CLIMB, event=event)
        if self._holding:
            self._holding = False
            self.events.append("inputs fresh again: the pipeline flies")
        if mission is None:
            return Intent(Send.PIPELINE)
        breach = check_geofence(self.config.geofence, telemetry, mission.mode, mission.estimate)
        if breach is not None:
            return self._release(
                Command.HOLD, breach.condition, f"geofence: {breach.detail}: PX4 Hold"
            )
        return self._mission(now_s, telemetry, mission)

    def _mission(self, now_s: float, telemetry: VehicleTelemetry, mission: MissionView) -> Intent:
        cfg = self.config
        mode = mission.mode
        if mode is FlightMode.LANDED:
            if self._landed_since_s is None:
                self._landed_since_s = now_s
            if cfg.goal_m is None and not telemetry.armed:
                return Intent(
                    Send.NOTHING,
                    event=self._enter(
                        Engagement.DONE, None, "landed and disarmed: mission complete"
                    ),
                )
            if (
                telemetry.armed
                and not self._disarm_tried
                and self._pending is None
                and now_s - self._landed_since_s > cfg.disarm_after_landed_s
            ):
                self._disarm_tried = True
                return self._issue(Send.PIPELINE, Command.DISARM, "still armed on the pad: disarm")
            return Intent(Send.PIPELINE)
        self._landed_since_s = None
        if mode is FlightMode.TAKEOFF and not telemetry.armed:
            if self._pending is None:
                return self._issue(Send.PIPELINE, Command.ARM, "take-off from the pad: arm")
            return Intent(Send.PIPELINE)
        if mode is FlightMode.GOAL and cfg.goal_m is not None:
            distance = math.dist(telemetry.position_m, cfg.goal_m)
            if distance <= cfg.goal_radius_m:
                self._pending = Command.HOLD
                event = self._enter(
                    Engagement.DONE, None, f"at the goal ({distance:.2f} m): PX4 Hold"
                )
                return Intent(Send.NOTHING, Command.HOLD, event)
        if mode is FlightMode.ABORTED:
            if self._aborted_since_s is None:
                self._aborted_since_s = now_s
            rally = mission.rally_m
            there = (
                rally is not None and math.dist(telemetry.position_m, rally) <= cfg.rally_radius_m
            )
            late = now_s - self._aborted_since_s > cfg.rally_timeout_s
            if there or late:
                where = "at the rally point" if there else "rally point not reached in time"
                return self._release(
                    Command.LAND,
                    mission.abort_condition or Condition.TARGET_LOST_LONG,
                    f"{mission.abort_reason or 'landing aborted'}: {where}, PX4 Land",
                )
        else:
            self._aborted_since_s = None
        return Intent(Send.PIPELINE)

    def _issue(self, send: Send, command: Command, event: str) -> Intent:
        self._pending = command
        self.events.append(event)
        return Intent(send, command, event)

    def _release(self, command: Command, condition: Condition, text: str) -> Intent:
        self._pending = command
        return Intent(Send.NOTHING, command, self._enter(Engagement.RELEASED, condition, text))

    # ------------------------------------------------------------------ results and failures

    def command_done(self, now_s: float, command: Command, ok: bool, detail: str = "") -> Intent:
        """A command's result; may ask for a follow-up (a failed Land falls back to Hold)."""
        if self._pending is command:
            self._pending = None
        if command is Command.OFFBOARD:
            if self.engagement is not Engagement.ENGAGING:
                return Intent(Send.NOTHING)
            if ok:
                self._offboard_acked_at_s = now_s
                return Intent(Send.PRIME)
            return Intent(
                Send.NOTHING,
                event=self._enter(
                    Engagement.IDLE, Condition.OFFBOARD_REFUSED, f"PX4 refused Offboard: {detail}"
                ),
            )
        if ok:
            return Intent(Send.NOTHING)
        if command is Command.LAND:
            self._pending = Command.HOLD
            return Intent(
                Send.NOTHING,
                Command.HOLD,
                self._enter(
                    Engagement.RELEASED, Condition.LAND_FAILED, f"PX4 Land failed ({detail}): Hold"
                ),
            )
        if command is Command.HOLD:
            event = f"PX4 Hold failed ({detail}): streaming stopped, PX4's failsafe decides"
            self.reason = Reason(Condition.HOLD_FAILED, event)
            self.events.append(event)
            return Intent(Send.NOTHING, event=event)
        if command is Command.ARM:
            return Intent(
                Send.NOTHING,
                event=self._enter(
                    Engagement.RELEASED,
                    Condition.ARMING_REFUSED,
                    f"arming refused ({detail}): staying on the pad",
                ),
            )
        event = f"disarm refused ({detail}): idle thrust, PX4 disarms by itself"
        self.events.append(event)
        return Intent(Send.PIPELINE, event=event)

    def setpoint_failed(self, detail: str) -> Intent:
        """Sending a setpoint raised: the link to PX4 is not what it should be."""
        if not self.flying:
            return Intent(Send.NOTHING)
        return self._release(
            Command.HOLD, Condition.SETPOINT_FAILED, f"setpoint not sent ({detail}): PX4 Hold"
        )

    def shutdown(self) -> Command | None:
        """SIGTERM: what to tell PX4 on the way out (nothing once the companion has let go)."""
        if not self.flying:
            return None
        telemetry = self.last_telemetry
        if telemetry is not None and telemetry.landed:
            return Command.DISARM if telemetry.armed else None
        return Command.HOLD
