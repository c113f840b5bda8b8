"""The application's own watchdog over its pipeline, camera and telemetry.

MAVSDK re-sends the last setpoint at 20 Hz by itself, so PX4's offboard-loss
failsafe never notices a companion whose pipeline has stalled: the vehicle
would keep flying a stale attitude for ever. This watchdog looks at the age
of what the pipeline lives on and decides, each tick of an independent timer,
what the vehicle must be sent instead:

* pipeline stalled (no fresh setpoint for ``max_setpoint_age_s``): fly a
  level attitude with a little more than hover thrust — hold and climb away
  from the pad — generated here, not the stale command;
* telemetry stale (``max_telemetry_age_s``): the loop cannot be closed at
  all, so hand the vehicle to PX4's own position hold (leave offboard);
* a hold that lasts longer than ``hold_timeout_s`` also ends in PX4 hold.
A stalled camera is not the watchdog's: the pipeline still closes the loop
on the autopilot's telemetry, and the automaton's lost-target rules (abort
the descent, then land clear) are the better answer than flying open loop.
``camera_stalled`` only says so, for the log and the service's health.
The verdict is a pure function of the ages, so it is tested without a clock.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from companion.messages import AttitudeSetpoint


class SafetyAction(enum.Enum):
    NONE = "none"
    HOLD_CLIMB = "hold_climb"
    AUTOPILOT_HOLD = "autopilot_hold"


@dataclass(frozen=True)
class WatchdogConfig:
    max_setpoint_age_s: float = 0.2
    max_frame_age_s: float = 0.5
    max_telemetry_age_s: float = 0.5
    hold_timeout_s: float = 3.0
    climb_thrust_margin: float = 0.04


@dataclass(frozen=True)
class Ages:
    """How old each input is at the watchdog tick (None: never received)."""

    setpoint_s: float | None
    telemetry_s: float | None
    frame_s: float | None = None
    uses_camera: bool = False


@dataclass(frozen=True)
class Verdict:
    action: SafetyAction
    reason: str = ""


def _stale(age: float | None, limit: float) -> bool:
    return age is None or age > limit


class ApplicationWatchdog:
    def __init__(self, config: WatchdogConfig) -> None:
        self.config = config
        self._holding_since_s: float | None = None

    def assess(self, now_s: float, ages: Ages) -> Verdict:
        cfg = self.config
        if _stale(ages.telemetry_s, cfg.max_telemetry_age_s):
            return Verdict(
                SafetyAction.AUTOPILOT_HOLD, f"telemetry stale ({_fmt(ages.telemetry_s)})"
            )
        reason = ""
        if _stale(ages.setpoint_s, cfg.max_setpoint_age_s):
            reason = f"pipeline stalled (last setpoint {_fmt(ages.setpoint_s)})"
        if not reason:
            self._holding_since_s = None
            return Verdict(SafetyAction.NONE)
        if self._holding_since_s is None:
            self._holding_since_s = now_s
        if now_s - self._holding_since_s > cfg.hold_timeout_s:
            return Verdict(SafetyAction.AUTOPILOT_HOLD, f"{reason} for > {cfg.hold_timeout_s:g} s")
        return Verdict(SafetyAction.HOLD_CLIMB, reason)

    def camera_stalled(self, ages: Ages) -> str | None:
        """Why the camera looks stalled (for the log and health), or None."""
        if ages.uses_camera and _stale(ages.frame_s, self.config.max_frame_age_s):
            return f"camera stalled (last frame {_fmt(ages.frame_s)})"
        return None

    def hold_climb_thrust(self, hover_thrust: float) -> float:
        """Slightly more than hover thrust: climb gently away from whatever is below."""
        return min(1.0, hover_thrust + self.config.climb_thrust_margin)

    def hold_climb_setpoint(
        self, t_s: float, yaw_rad: float, hover_thrust: float
    ) -> AttitudeSetpoint:
        """Level, heading held, slightly more than hover thrust: climb gently away."""
        return AttitudeSetpoint(t_s, 0.0, 0.0, yaw_rad, 0.0, self.hold_climb_thrust(hover_thrust))


def _fmt(age: float | None) -> str:
    return "never" if age is None else f"{age:.2f} s ago"
