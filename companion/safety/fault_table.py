"""Every failure the companion can meet, and its one defined safe action.

This is the single table the rest follows: the supervisor and the landing
automaton implement each row (``Rule.where`` says which), README's fault
table is this table with what the UAV did in fast mode and hil, and
``tests/test_fault_table.py`` checks that README lists every row and that
every row's behaviour is tested. A failure without a row is a bug.

The actions, from the least to the most drastic:

* ``ABORT_DESCENT``: the automaton leaves LAND for HOVER_TRACK and climbs
  back — unless below ``commit_height_m`` over the pad, where finishing the
  descent is safer than turning back (each row's timing says so).
* ``HOLD_CLIMB``: the companion's own level, slightly-above-hover setpoint,
  generated without the stalled part; bounded in time.
* ``LAND_CLEAR``: the automaton's ABORTED mode flies to the rally point (a
  configured world point, or one beside the rover's track), then the
  supervisor hands the vehicle to PX4 Land there and lets go.
* ``AUTOPILOT_HOLD``: PX4 Hold (``offboard.stop()``, which also stops
  MAVSDK's re-sending at once, so if the Hold request itself is lost PX4's
  offboard-loss failsafe takes over); the companion has let go.
* ``LET_GO``: send nothing more — no setpoint, no mode, no arm command, not
  even on shutdown; the rover is told HANDED_OVER and drops the UAV.
* ``STAY_IDLE`` / ``STAY_ON_PAD``: do nothing (the vehicle stays where the
  pilot or the landing left it).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Action(enum.Enum):
    STAY_IDLE = "stay idle"
    STAY_ON_PAD = "stay on the pad"
    ABORT_DESCENT = "abort the descent"
    HOLD_CLIMB = "hold and climb"
    LAND_CLEAR = "land clear of the rover"
    AUTOPILOT_HOLD = "PX4 Hold"
    LET_GO = "let go"
    CATCH_FALL = "catch the fall"


class Condition(enum.Enum):
    NOT_ENGAGED = "service started, not engaged"
    STARTED_IN_OFFBOARD = "service started while PX4 is in Offboard"
    PILOT_TAKEOVER = "PX4 left Offboard for a mode the companion did not ask for"
    OFFBOARD_REFUSED = "PX4 refused Offboard"
    ENGAGE_ON_GROUND = "engage while the vehicle is on the ground"
    ARMING_REFUSED = "PX4 refused to arm for the take-off from the pad"
    DISARM_REFUSED = "PX4 refused to disarm on the pad"
    TELEMETRY_LOST = "autopilot telemetry stale"
    PIPELINE_STALLED = "no fresh setpoint from the pipeline"
    PIPELINE_STALLED_LONG = "pipeline stalled for longer than hold_timeout_s"
    SETPOINT_FAILED = "sending a setpoint failed"
    HOLD_FAILED = "PX4 Hold request failed"
    LAND_FAILED = "PX4 Land request failed"
    CAMERA_STOPPED = "no camera frames"
    CAMERA_FROZEN = "the camera repeats one image while the vehicle moves"
    TARGET_LOST = "no fresh fix of the pad during the descent"
    TARGET_LOST_LONG = "no usable estimate for lost_abort_s"
    PAD_MISSED = "low in the descent, the pad will not be under the UAV"
    TOUCHDOWN_UNCONFIRMED = "climbing after a touchdown the companion sensed, before PX4's"
    TOUCHDOWN_FALLING = "falling after a touchdown the companion sensed, before PX4's"
    ROVER_LINK_SILENT = "no fresh landing flag"
    ROVER_LINK_SILENT_LONG = "no landing flag for rover_silent_abort_s"
    ROVER_UNSAFE = "the rover says landing is unsafe"
    ROVER_UNSAFE_LONG = "the rover unsafe for rover_unsafe_abort_s"
    LANDING_WINDOW_CLOSING = "low in the descent, the rover's straight road ends before it would"
    NO_LANDING_WINDOW = "the rover's route has no straight stretch the last metre fits in"
    WAITED_TOO_LONG = "engaged for max_wait_s without a landing"
    GEOFENCE_CEILING = "above the altitude ceiling"
    GEOFENCE_FLOOR = "below the altitude floor away from the pad"
    GEOFENCE_DISTANCE = "farther from the pad than max_distance_m"
    SHUTDOWN_ENGAGED = "SIGTERM while flying the vehicle"
    SHUTDOWN_RELEASED = "SIGTERM after letting go"
    SERVICE_CRASH = "the service dies in flight"
    ROVER_RESTART = "the rover daemon restarts"
    LINK_FORGERY = "forged or replayed rover-link frames"


@dataclass(frozen=True)
class Rule:
    condition: Condition
    action: Action
    timing: str
    where: str
    """The module that implements the row."""


FAULT_TABLE: tuple[Rule, ...] = (
    Rule(
        Condition.NOT_ENGAGED,
        Action.STAY_IDLE,
        "until an engage: the pilot's RC switch to Offboard, or the rover's engage",
        "safety.supervisor",
    ),
    Rule(
        Condition.STARTED_IN_OFFBOARD,
        Action.STAY_IDLE,
        "nothing is streamed, so PX4's offboard-loss failsafe takes the vehicle "
        "after COM_OF_LOSS_T",
        "safety.supervisor",
    ),
    Rule(
        Condition.PILOT_TAKEOVER,
        Action.LET_GO,
        "at the first telemetry showing the new mode (PX4 heartbeat, ≤ 1 s)",
        "safety.supervisor",
    ),
    Rule(
        Condition.OFFBOARD_REFUSED,
        Action.STAY_IDLE,
        "at the refusal; no retry until a new engage",
        "safety.supervisor",
    ),
    Rule(
        Condition.ENGAGE_ON_GROUND,
        Action.STAY_IDLE,
        "the companion never arms or takes off by itself: the pilot takes off first",
        "safety.supervisor",
    ),
    Rule(
        Condition.ARMING_REFUSED,
        Action.STAY_ON_PAD,
        "at the refusal; the pad stays occupied, so the others escalate",
        "safety.supervisor",
    ),
    Rule(
        Condition.DISARM_REFUSED,
        Action.STAY_ON_PAD,
        "idle thrust; PX4 disarms by itself (COM_DISARM_LAND)",
        "safety.supervisor",
    ),
    Rule(
        Condition.TELEMETRY_LOST,
        Action.AUTOPILOT_HOLD,
        "older than watchdog.max_telemetry_age_s (0.5 s)",
        "safety.supervisor",
    ),
    Rule(
        Condition.PIPELINE_STALLED,
        Action.HOLD_CLIMB,
        "older than watchdog.max_setpoint_age_s (0.2 s), from an independent timer",
        "safety.supervisor",
    ),
    Rule(
        Condition.PIPELINE_STALLED_LONG,
        Action.AUTOPILOT_HOLD,
        "hold-and-climb longer than watchdog.hold_timeout_s (3 s)",
        "safety.supervisor",
    ),
    Rule(Condition.SETPOINT_FAILED, Action.AUTOPILOT_HOLD, "at the failure", "safety.supervisor"),
    Rule(
        Condition.HOLD_FAILED,
        Action.LET_GO,
        "at the failure: streaming has stopped, PX4's offboard-loss failsafe acts",
        "safety.supervisor",
    ),
    Rule(Condition.LAND_FAILED, Action.AUTOPILOT_HOLD, "at the failure", "safety.supervisor"),
    Rule(
        Condition.CAMERA_STOPPED,
        Action.ABORT_DESCENT,
        "as TARGET_LOST: the estimate ages, then TARGET_LOST_LONG",
        "landing.automaton",
    ),
    Rule(
        Condition.CAMERA_FROZEN,
        Action.ABORT_DESCENT,
        "repeated frames are dropped after 3 identical ones while the vehicle moves, "
        "then as CAMERA_STOPPED",
        "sensing.frozen_camera",
    ),
    Rule(
        Condition.TARGET_LOST,
        Action.ABORT_DESCENT,
        "fix older than lost_in_land_s (0.6 s) above final_height_m (0.5 m); "
        "below it the descent is finished",
        "landing.automaton",
    ),
    Rule(
        Condition.PAD_MISSED,
        Action.ABORT_DESCENT,
        "below commit_height_m (0.5 m), still sinking, the pad predicted 0.3 s ahead "
        "farther than miss_radius_m (0.45 m): go around to the close track",
        "landing.automaton",
    ),
    Rule(
        Condition.TOUCHDOWN_UNCONFIRMED,
        Action.ABORT_DESCENT,
        "rising faster than touch_rise_mps (0.1 m/s) for touch_rise_s (0.1 s) while the "
        "motors spool down and PX4 "
        "has not reported the landing: the spool-down ends, the descent is flown again, "
        "and its next sensed touchdown must rest touch_rest_again_s (1 s)",
        "landing.automaton",
    ),
    Rule(
        Condition.TOUCHDOWN_FALLING,
        Action.CATCH_FALL,
        "sinking faster than spool_catch_mps (0.15 m/s) while the motors spool down and PX4 "
        "has not reported the landing: the thrust rises toward the one it rested on, "
        "spool_catch_gain_s_per_m (2) × the excess, at most spool_catch_max (1.3) × it",
        "pipeline",
    ),
    Rule(
        Condition.TARGET_LOST_LONG,
        Action.LAND_CLEAR,
        "no usable estimate for lost_abort_s (10 s)",
        "landing.automaton",
    ),
    Rule(
        Condition.ROVER_LINK_SILENT,
        Action.ABORT_DESCENT,
        "flag older than rover_link.max_age_s (0.5 s); below commit_height_m it is finished",
        "landing.automaton",
    ),
    Rule(
        Condition.ROVER_LINK_SILENT_LONG,
        Action.LAND_CLEAR,
        "no flag for rover_silent_abort_s (15 s)",
        "landing.automaton",
    ),
    Rule(
        Condition.ROVER_UNSAFE,
        Action.ABORT_DESCENT,
        "at the flag; below commit_height_m it is finished",
        "landing.automaton",
    ),
    Rule(
        Condition.ROVER_UNSAFE_LONG,
        Action.LAND_CLEAR,
        "unsafe without a break for rover_unsafe_abort_s (120 s)",
        "landing.automaton",
    ),
    Rule(
        Condition.LANDING_WINDOW_CLOSING,
        Action.ABORT_DESCENT,
        "with a known landing window, between commit_height_m (0.5 m) and window_floor_m "
        "(1 m), the straight road left shorter than the rest of the descent and "
        "window_on_pad_s (0.5 s) on the pad: go around to the close track for "
        "window_go_around_s (1 s), wait there through the corner; a start down there "
        "needs window_start_margin_s (0.5 s) on top",
        "landing.automaton",
    ),
    Rule(
        Condition.NO_LANDING_WINDOW,
        Action.LAND_CLEAR,
        "for no_window_abort_s (20 s) neither the stretch the rover is on nor the next "
        "lasts the descent from the close track (1 m) plus the margin",
        "landing.automaton",
    ),
    Rule(
        Condition.WAITED_TOO_LONG,
        Action.LAND_CLEAR,
        "engaged for max_wait_s (600 s) without touching down",
        "landing.automaton",
    ),
    Rule(
        Condition.GEOFENCE_CEILING,
        Action.AUTOPILOT_HOLD,
        "above geofence.ceiling_m",
        "safety.geofence",
    ),
    Rule(
        Condition.GEOFENCE_FLOOR,
        Action.AUTOPILOT_HOLD,
        "below geofence.floor_m farther than floor_radius_m from the pad",
        "safety.geofence",
    ),
    Rule(
        Condition.GEOFENCE_DISTANCE,
        Action.AUTOPILOT_HOLD,
        "farther than geofence.max_distance_m from the pad while following it",
        "safety.geofence",
    ),
    Rule(
        Condition.SHUTDOWN_ENGAGED,
        Action.AUTOPILOT_HOLD,
        "airborne: PX4 Hold; on the pad: disarm",
        "service.flight_service",
    ),
    Rule(
        Condition.SHUTDOWN_RELEASED,
        Action.LET_GO,
        "no mode or arm command on the way out",
        "service.flight_service",
    ),
    Rule(
        Condition.SERVICE_CRASH,
        Action.STAY_IDLE,
        "the stream stops, PX4's offboard-loss failsafe holds (COM_OF_LOSS_T); "
        "systemd restarts the service, which starts idle",
        "deploy/systemd",
    ),
    Rule(
        Condition.ROVER_RESTART,
        Action.ABORT_DESCENT,
        "the flag goes stale while the daemon restarts (as ROVER_LINK_SILENT); "
        "its queue is restored from its state directory",
        "rover_link",
    ),
    Rule(
        Condition.LINK_FORGERY,
        Action.STAY_IDLE,
        "the frame is refused and counted; nothing else changes",
        "rover_link",
    ),
)

RULES: dict[Condition, Rule] = {rule.condition: rule for rule in FAULT_TABLE}
assert len(RULES) == len(FAULT_TABLE) == len(Condition), "one rule per condition"
