"""The companion's middle for one UAV: inputs of one control cycle → setpoint.

This is the whole on-vehicle decision path — estimator, Fig. 5a automaton,
SDRE controller, and what follows touchdown (take-off, flight to the goal) —
with no I/O. The emulator's fast mode, the hil service and the log player
all drive this same object; they differ only in where the inputs come from
and where the setpoint goes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from companion.approach.intercept import Airframe, InterceptConfig, InterceptProfile
from companion.control.error_state import Station
from companion.control.ground_effect import ground_effect_factor
from companion.control.landing_controller import ControllerConfig, SdreLandingController
from companion.estimation.vision_estimator import VisionEstimatorConfig
from companion.landing.automaton import AutomatonConfig, LandingAutomaton
from companion.messages import (
    AttitudeSetpoint,
    CameraFrame,
    ControlCommand,
    Detection,
    FlightMode,
    LandingFlag,
    ModeTransition,
    RoverState,
    TargetEstimate,
    Vec3,
    VehicleTelemetry,
)
from companion.safety.supervisor import MissionView

GOAL_DESCENT_M = 5.0  # horizontal distance from the goal at which the descent to it starts


class TargetEstimator(Protocol):
    """Anything that turns a cycle's sensing into a target estimate (or None: no target)."""

    source: str

    def update(
        self, telemetry: VehicleTelemetry, frame: CameraFrame | None, rover: RoverState | None
    ) -> TargetEstimate | None: ...


@dataclass(frozen=True)
class PipelineConfig:
    uav_id: int
    station: Station = field(default_factory=Station)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    automaton: AutomatonConfig = field(default_factory=AutomatonConfig)
    goal_m: Vec3 | None = None
    # Leaving the pad, climb this far above the stations before heading for the goal:
    # the others wait at their stations, and a straight line from the pad to a goal
    # at station height would cut through them (1.5 m from one, paper Fig. 10a).
    transit_above_station_m: float = 4.0
    vision: VisionEstimatorConfig = field(default_factory=VisionEstimatorConfig)
    # Where an aborted landing ends (then PX4 Land): a world point, or — when None —
    # rally_side_m beside the rover's track, on this UAV's side of it.
    rally_m: Vec3 | None = None
    rally_side_m: float = 15.0
    # After a touchdown the companion sensed itself (PX4's land detector has not yet
    # spoken), the thrust ramps from the last command to idle over this long, level:
    # if the UAV was in fact floating a few centimetres above the pad in ground
    # effect, it settles instead of dropping (6 cm of free fall is 1.1 m/s, a hard
    # landing; measured on Fig. 9a in the field profile with an instant idle).
    spool_down_s: float = 1.0
    # While PX4 has not confirmed the touchdown, a spool-down that finds the UAV sinking
    # faster than ``spool_catch_mps`` was started over a float (the pad out of view in the
    # last decimetres, the baro's drift unmeasured: the height read 5 cm high, the
    # ground-effect division was too weak and the UAV hovered 6 cm up, read as resting).
    # Idling from there it fell those 6 cm at 0.6 m/s (`field-staircase-5mps-route`, seed 0).
    # The thrust is then raised toward the one it rested on, in proportion to the excess
    # speed (``spool_catch_gain_s_per_m``: 2 s/m is 2 g of braking per m/s of excess,
    # settling in about 0.05 s), so it comes down the rest of the way at about that speed.
    # Resting on the pad it does not sink, and the ramp is all there is; the velocity's
    # noise and bias (0.05 m/s each in the field) stay below the threshold.
    spool_catch_mps: float = 0.15
    spool_catch_gain_s_per_m: float = 2.0
    spool_catch_max: float = 1.3
    # How a UAV far behind a fast rover gets to its station (companion.approach).
    intercept: InterceptConfig = field(default_factory=InterceptConfig)


@dataclass(frozen=True)
class CycleInputs:
    telemetry: VehicleTelemetry
    flag: LandingFlag | None = None
    frame: CameraFrame | None = None
    rover: RoverState | None = None


@dataclass(frozen=True)
class CycleOutputs:
    mode: FlightMode
    estimate: TargetEstimate | None
    detection: Detection | None
    transitions: tuple[ModeTransition, ...]
    command: ControlCommand | None
    setpoint: AttitudeSetpoint | None  # None while on the pad: nothing to fly


def waypoint_estimate(telemetry: VehicleTelemetry, target_m: np.ndarray) -> TargetEstimate:
    """A fixed world point in the estimate's form, so one controller flies every mode."""
    rel = target_m - np.asarray(telemetry.position_m)
    vel = telemetry.velocity_mps
    return TargetEstimate(
        t_s=telemetry.t_s,
        source="waypoint",
        rel_position_m=(float(rel[0]), float(rel[1]), float(rel[2])),
        rel_velocity_mps=(-vel[0], -vel[1], -vel[2]),
        rover_acceleration_mps2=(0.0, 0.0, 0.0),
        rover_heading_rad=telemetry.yaw_rad,
        rover_yaw_rate_radps=0.0,
    )


class LandingPipeline:
    def __init__(self, config: PipelineConfig, estimator: TargetEstimator) -> None:
        self.config = config
        self.estimator = estimator
        automaton_config = config.automaton
        if (config.goal_m is not None) != automaton_config.has_goal:
            automaton_config = replace(automaton_config, has_goal=config.goal_m is not None)
        # The landing window is judged on the descent this controller flies, and on the
        # height it waits out a corner at: one source for each.
        descent, close = config.controller.descent, config.controller.close_track
        automaton_config = replace(
            automaton_config,
            window_touchdown_mps=descent.touchdown_speed_mps,
            window_speed_per_height_per_s=descent.speed_per_height_per_s,
            window_hold_height_m=close.min_height_m,
        )
        self.automaton = LandingAutomaton(config.uav_id, automaton_config)
        self.controller = SdreLandingController(config.controller, config.station)
        self.intercept = InterceptProfile(
            config.intercept,
            config.station,
            Airframe(config.controller.limits.max_tilt_deg, config.intercept.drag_per_s),
        )
        self._takeoff_from_m: np.ndarray | None = None
        self._abort_hold_m: np.ndarray | None = None
        self._last_thrust: float | None = None
        self._last_tilt: tuple[float, float] = (0.0, 0.0)
        self._spool_from: tuple[float, float] | None = None
        """(when the spool-down began, the last thrust before it)."""

    @property
    def takeoff_climb_m(self) -> float:
        """From the pad straight up to the transit height (above the stations)."""
        return self.config.station.height_m + self.config.transit_above_station_m

    @property
    def mode(self) -> FlightMode:
        return self.automaton.mode

    def _waypoint(self, telemetry: VehicleTelemetry) -> np.ndarray:
        if self.mode is FlightMode.TAKEOFF:
            assert self._takeoff_from_m is not None
            return self._takeoff_from_m + np.array([0.0, 0.0, self.takeoff_climb_m])
        assert self.config.goal_m is not None and self._takeoff_from_m is not None
        goal = np.array(self.config.goal_m, dtype=float)
        # Cruise at the transit height and come down only near the goal, so the way
        # out stays above the stations the others wait at.
        transit_z = float(self._takeoff_from_m[2]) + self.takeoff_climb_m
        far = math.hypot(*(goal[:2] - np.asarray(telemetry.position_m[:2]))) > GOAL_DESCENT_M
        if far and goal[2] < transit_z:
            goal[2] = transit_z
        return goal

    def _advance(
        self,
        telemetry: VehicleTelemetry,
        flag: LandingFlag | None,
        estimate: TargetEstimate | None,
        may_descend: bool = True,
    ) -> list[ModeTransition]:
        transitions = []
        switched = self.automaton.update(telemetry, flag, estimate, may_descend)
        if switched is not None:
            transitions.append(switched)
            if switched.to_mode is FlightMode.TAKEOFF:
                self._takeoff_from_m = np.array(telemetry.position_m, dtype=float)
                self.controller.observer.reset()
            if switched.to_mode is FlightMode.ABORTED:
                self._abort_hold_m = self._rally_point(telemetry, estimate)
        if self.mode is FlightMode.TAKEOFF:
            climbed = telemetry.position_m[2] - self._takeoff_from_m[2]  # type: ignore[index]
            if climbed >= self.takeoff_climb_m - 0.3:
                reached = self.automaton.reach_goal(telemetry.t_s)
                if reached is not None:
                    transitions.append(reached)
        return transitions

    def _rally_point(
        self, telemetry: VehicleTelemetry, estimate: TargetEstimate | None
    ) -> np.ndarray:
        """Where to go when the landing is given up: clear of the rover, at station height.

        A configured point wins; otherwise ``rally_side_m`` to this UAV's side of the
        rover's heading (left for a station on the left or straight behind), and where
        nothing is known of the rover, here. PX4 Land follows there.
        """
        cfg = self.config
        x, y, z = telemetry.position_m
        safe_z = max(z, cfg.vision.pad_height_m + cfg.station.height_m)
        if cfg.rally_m is not None:
            return np.array(cfg.rally_m, dtype=float)
        if estimate is None:
            return np.array([x, y, safe_z])
        side = 1.0 if cfg.station.left_m >= 0.0 else -1.0
        heading = estimate.rover_heading_rad
        return np.array(
            [
                x - side * cfg.rally_side_m * math.sin(heading),
                y + side * cfg.rally_side_m * math.cos(heading),
                safe_z,
            ]
        )

    @property
    def rally_m(self) -> Vec3 | None:
        if self._abort_hold_m is None:
            return None
        x, y, z = (float(v) for v in self._abort_hold_m)
        return (x, y, z)

    def mission_view(self, out: CycleOutputs) -> MissionView:
        """What the safety supervisor needs of this cycle."""
        automaton = self.automaton
        return MissionView(
            mode=out.mode,
            estimate=out.estimate,
            rally_m=self.rally_m,
            abort_reason=automaton.abort_reason,
            abort_condition=automaton.abort_condition,
        )

    def _close_tracking(self, flag: LandingFlag | None, estimate: TargetEstimate | None) -> bool:
        """A cleared UAV waits close behind the pad — unless it has lost the pad: then it
        climbs back to its station, where the camera sees widest."""
        return (
            flag is not None
            and flag.cleared_uav_id == self.config.uav_id
            and estimate is not None
            and estimate.valid
        )

    def step(self, inputs: CycleInputs) -> CycleOutputs:
        telemetry = inputs.telemetry
        estimate = self.estimator.update(telemetry, inputs.frame, inputs.rover)
        detection = getattr(self.estimator, "last_detection", None)
        intercepting = self.intercept.update(
            self.mode, telemetry, estimate, self._close_tracking(inputs.flag, estimate)
        )
        transitions = self._advance(telemetry, inputs.flag, estimate, not intercepting)
        mode = self.mode
        command: ControlCommand | None = None
        setpoint: AttitudeSetpoint | None = None
        if mode in (FlightMode.TAKEOFF, FlightMode.GOAL):
            target = waypoint_estimate(telemetry, self._waypoint(telemetry))
            command, setpoint = self.controller.step(mode, telemetry, target)
        elif mode is FlightMode.ABORTED:
            assert self._abort_hold_m is not None
            target = waypoint_estimate(telemetry, self._abort_hold_m)
            command, setpoint = self.controller.step(FlightMode.GOAL, telemetry, target)
        elif mode in (FlightMode.HOVER_TRACK, FlightMode.LAND):
            if estimate is None:
                # Nothing to track yet: brake and hold where we are.
                target = waypoint_estimate(telemetry, np.asarray(telemetry.position_m))
                command, setpoint = self.controller.step(FlightMode.GOAL, telemetry, target)
            else:
                cleared = self._close_tracking(inputs.flag, estimate)
                reference = estimate
                if intercepting and mode is FlightMode.HOVER_TRACK:
                    # Flying the intercept to the station: its reference, not the pad.
                    reference, cleared = self.intercept.shaped(estimate), False
                # Waiting out a corner the rover knows of, not a go-around or a lost pad
                # on a safe road: there the height is what finds the pad again (the road
                # at 6 m/s, seed 2, came down blind and never saw it again).
                flag = inputs.flag
                window = flag.window if flag is not None else None
                wait_low = window is not None and flag is not None and not flag.safe
                left = window.straight_left_s if window is not None else None
                command, setpoint = self.controller.step(
                    mode, telemetry, reference, cleared, wait_low, left
                )
        elif mode is FlightMode.LANDED:
            setpoint = self._spool_down(telemetry)
        if mode is not FlightMode.LANDED:
            self._spool_from = None
            self._last_thrust = None if setpoint is None else setpoint.thrust
            if setpoint is not None:
                self._last_tilt = (setpoint.roll_rad, setpoint.pitch_rad)
        return CycleOutputs(mode, estimate, detection, tuple(transitions), command, setpoint)

    def _spool_down(self, telemetry: VehicleTelemetry) -> AttitudeSetpoint | None:
        """Thrust ramping to idle until PX4 reports the touchdown; None (idle) after.

        The tilt is the last command's, not level: over a fast rover it is what keeps
        pace against the drag (27° at 20 m/s), and a UAV still floating in ground effect
        that levels decelerates at 5 m/s² and met the pad 1.7 m/s slower than it moved
        (a hard landing, measured on the 20 m/s road in the field profile).
        """
        if telemetry.landed or self._last_thrust is None:
            return None
        if self._spool_from is None:
            self._spool_from = (telemetry.t_s, self._last_thrust)
        since, rest_thrust = self._spool_from
        # From at most the lift the last thrust would give in the strongest ground effect
        # (×4/3 at the pad): a UAV floating a few centimetres up that spooled down from its
        # last thrust rose on the cushion first, 0.1-0.3 m, and the field campaign's road at
        # 8 m/s (seed 9) then flew off the pad and back onto it.
        cfg = self.config
        start = rest_thrust / ground_effect_factor(cfg.controller.rotor_radius_m, 0.0)
        left = max(0.0, 1.0 - (telemetry.t_s - since) / cfg.spool_down_s)
        roll, pitch = self._last_tilt
        thrust = max(start * left, self._catch(telemetry, rest_thrust))
        return AttitudeSetpoint(telemetry.t_s, roll, pitch, telemetry.yaw_rad, 0.0, thrust)

    def _catch(self, telemetry: VehicleTelemetry, rest_thrust: float) -> float:
        """The thrust that stops a spool-down's fall at ``spool_catch_mps`` (0 if not sinking),
        from ``rest_thrust``, the last one before the rest was sensed."""
        cfg = self.config
        excess = -telemetry.velocity_mps[2] - cfg.spool_catch_mps
        if excess <= 0.0:
            return 0.0
        scale = min(cfg.spool_catch_max, 1.0 + cfg.spool_catch_gain_s_per_m * excess)
        return rest_thrust * scale
