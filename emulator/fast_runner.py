"""Fast mode: the whole cooperative landing in one process on the simulated clock.

The emulator owns the world (rover motion, airframes, wind, cameras, contact
and scoring); the companion's real objects (estimator, automaton, controller)
and the rover daemon's real schedule (``RoverCoordinator``) run in the loop
unchanged, and talk through the DBC message set on a python-can virtual bus
(``fast_link``) — the same bytes a CAN-linked rover and UAV exchange. The run
is a pure function of the scenario and its seed: no wall clock, no threads,
no global random state.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from companion.control.attitude_mapping import AttitudeLimits
from companion.control.error_state import Station
from companion.control.landing_controller import ControllerConfig
from companion.estimation.estimator_factory import build_estimator, vision_config
from companion.estimation.truth import relative_estimate
from companion.landing.automaton import AutomatonConfig
from companion.messages import (
    AttitudeSetpoint,
    CameraFrame,
    FlightMode,
    LandingFlag,
    ModeTransition,
    RoverState,
    VehicleTelemetry,
)
from companion.pipeline import CycleInputs, LandingPipeline, PipelineConfig
from emulator.camera_renderer import CameraRenderer
from emulator.fast_link import FastRoverLink
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.result import RunResult, UavResult
from emulator.rover_motion import RoverMotion
from emulator.scenario import LandingPolicySpec, Scenario, UavSpec
from emulator.touchdown import Contact, ContactKind, detect_contact
from emulator.wind import WindField
from rover_link.landing_policy import SafetyThresholds
from rover_link.messages import UavPhase

SUPPORTED_ESTIMATORS = ("truth", "vision", "cooperative")
CAMERA_ESTIMATORS = ("vision", "cooperative")


class EstimatorUnavailableError(ValueError):
    """The scenario asks for an estimator this build cannot run in fast mode."""


@dataclass
class UavTrace:
    """What the plots need, sampled at the control rate."""

    t_s: list[float] = field(default_factory=list)
    position_m: list[tuple[float, float, float]] = field(default_factory=list)
    rel_position_m: list[tuple[float, float, float]] = field(default_factory=list)
    rel_velocity_mps: list[tuple[float, float, float]] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)
    transitions: list[ModeTransition] = field(default_factory=list)
    contact: Contact | None = None


@dataclass
class RunTrace:
    t_s: list[float] = field(default_factory=list)
    rover_position_m: list[tuple[float, float, float]] = field(default_factory=list)
    rover_heading_rad: list[float] = field(default_factory=list)
    landing_safe: list[bool] = field(default_factory=list)
    uavs: dict[int, UavTrace] = field(default_factory=dict)


def start_state(spec: UavSpec, rover: RoverState) -> QuadrotorState:
    """Hovering at ``offset_m`` in the rover's frame at t = 0, facing the rover's heading."""
    c, s = math.cos(rover.heading_rad), math.sin(rover.heading_rad)
    ox, oy, oz = spec.offset_m
    position = np.array(
        [rover.position_m[0] + c * ox - s * oy, rover.position_m[1] + s * ox + c * oy, oz]
    )
    return QuadrotorState(position, np.zeros(3), yaw_rad=rover.heading_rad)


class EmulatedUav:
    """One UAV in fast mode: its airframe (emulator) and its companion pipeline (real)."""

    def __init__(
        self,
        spec: UavSpec,
        scenario: Scenario,
        rover: RoverState,
        estimator: str,
        camera_rng: np.random.Generator,
    ) -> None:
        self.spec = spec
        vehicle = scenario.vehicle
        self.airframe = PointMassQuadrotor(vehicle, start_state(spec, rover))
        config = pipeline_config(spec, scenario)
        self.estimator = estimator
        self.pipeline = LandingPipeline(config, build_estimator(estimator, config))
        self.renderer: CameraRenderer | None = None
        if estimator in CAMERA_ESTIMATORS:
            self.renderer = CameraRenderer(
                scenario.camera, scenario.disturbance, scenario.rover, camera_rng
            )
        self.frame_period_s = 1.0 / scenario.camera.rate_hz
        self.next_frame_t_s = 0.0
        self.pending_frame: CameraFrame | None = None
        self.setpoint = AttitudeSetpoint(
            0.0, 0.0, 0.0, rover.heading_rad, 0.0, vehicle.hover_thrust
        )
        self.result = UavResult(id=spec.id)
        self.trace = UavTrace()
        self.on_pad = False
        self.finished = False
        self.pad_offset_m: tuple[float, float] = (0.0, 0.0)

    @property
    def airborne(self) -> bool:
        return not self.on_pad and not self.finished

    def telemetry(self, t_s: float) -> VehicleTelemetry:
        return self.airframe.telemetry(t_s, armed=not self.on_pad, landed=self.on_pad)

    def capture(self, t_s: float, rover_now: Callable[[], RoverState]) -> None:
        """The camera's shutter: a frame from the true pose now, handed over next cycle."""
        if self.renderer is None or t_s + 1e-9 < self.next_frame_t_s:
            return
        self.next_frame_t_s += self.frame_period_s
        if self.on_pad or self.finished:
            return
        state = self.airframe.state
        frame = self.renderer.render(
            t_s, state.position_m, state.roll_rad, state.pitch_rad, state.yaw_rad, rover_now()
        )
        if frame is not None:
            self.pending_frame = frame

    def take_frame(self) -> CameraFrame | None:
        frame, self.pending_frame = self.pending_frame, None
        return frame


class _RoverAt:
    """The rover at one instant, evaluated on the first call only: most physics steps never ask.

    A two-slot class rather than ``functools.cache(partial(...))``: it is built 200 times a
    simulated second, and the cache's wrapper cost more than the path evaluations it saved.
    """

    __slots__ = ("_motion", "_state", "_t_s")

    def __init__(self, motion: RoverMotion, t_s: float) -> None:
        self._motion = motion
        self._t_s = t_s
        self._state: RoverState | None = None

    def __call__(self) -> RoverState:
        if self._state is None:
            self._state = self._motion.state_at(self._t_s)
        return self._state


def safety_thresholds(landing: LandingPolicySpec) -> SafetyThresholds:
    """The rover's landing policy as the scenario's ``[landing]`` table gives it."""
    return SafetyThresholds(
        policy=landing.policy,
        max_yaw_rate_dps=landing.max_yaw_rate_dps,
        max_accel_mps2=landing.max_accel_mps2,
        settle_s=landing.settle_s,
        headings_deg=landing.headings_deg,
        heading_tolerance_deg=landing.heading_tolerance_deg,
    )


def pipeline_config(spec: UavSpec, scenario: Scenario) -> PipelineConfig:
    """The companion configuration an integrator would write for this airframe and station."""
    vehicle = scenario.vehicle
    station = Station(
        behind_m=-spec.offset_m[0],
        left_m=spec.offset_m[1],
        height_m=spec.offset_m[2] - scenario.rover.pad_height_m,
    )
    limits = AttitudeLimits(max_tilt_deg=vehicle.max_tilt_deg, hover_thrust=vehicle.hover_thrust)
    camera = scenario.camera
    return PipelineConfig(
        uav_id=spec.id,
        station=station,
        controller=ControllerConfig(limits=limits),
        automaton=AutomatonConfig(has_goal=spec.goal_m is not None),
        goal_m=spec.goal_m,
        vision=vision_config(
            width_px=camera.width_px,
            height_px=camera.height_px,
            hfov_deg=camera.hfov_deg,
            tilt_deg=camera.tilt_deg,
            pad_height_m=scenario.rover.pad_height_m,
            pixel_noise_px=scenario.disturbance.pixel_noise_px,
        ),
    )


class FastRun:
    """One fast-mode run; ``run()`` returns the result and the trace for plotting."""

    def __init__(self, scenario: Scenario, estimator: str | None = None) -> None:
        self.scenario = scenario
        self.estimator = estimator or scenario.estimator
        if self.estimator not in SUPPORTED_ESTIMATORS:
            raise EstimatorUnavailableError(
                f"estimator {self.estimator!r} is not available in fast mode yet "
                f"(available: {', '.join(SUPPORTED_ESTIMATORS)}); run with --estimator truth"
            )
        self.rover_motion = RoverMotion(scenario.rover)
        rover0 = self.rover_motion.state_at(0.0)
        seeds = np.random.SeedSequence(scenario.seed).spawn(len(scenario.uavs))
        # Each UAV's camera draws from a child of its own seed: adding a camera leaves
        # the wind of a seed unchanged.
        self.uavs = [
            EmulatedUav(
                spec, scenario, rover0, self.estimator, np.random.default_rng(seed.spawn(1)[0])
            )
            for spec, seed in zip(scenario.uavs, seeds, strict=True)
        ]
        self.winds = [
            WindField(scenario.disturbance, np.random.default_rng(seed)) for seed in seeds
        ]
        self.link = FastRoverLink(
            safety_thresholds(scenario.landing), [u.spec.id for u in self.uavs]
        )
        self.trace = RunTrace(uavs={u.spec.id: u.trace for u in self.uavs})
        self.min_separation_m = math.inf
        self.landed_order: list[int] = []  # the referee's: the order of good touchdowns
        self._pad_top_m = self.rover_motion.state_at(0.0).position_m[2]  # the rover is level

    def _landing_flag(self, rover: RoverState) -> LandingFlag:
        """The rover's cycle: its coordinator decides, the flag goes out on the bus."""
        return self.link.broadcast(rover)

    def _control(self, uav: EmulatedUav, rover: RoverState, flag: LandingFlag) -> None:
        """One companion cycle on what this UAV heard (``flag`` is the rover's, for the trace)."""
        telemetry = uav.telemetry(rover.t_s)
        frame = uav.take_frame()
        heard_flag, heard_rover = self.link.hear(uav.spec.id, rover.t_s)
        inputs = CycleInputs(
            telemetry=telemetry,
            flag=heard_flag,
            frame=frame,
            rover=self._rover_known(uav, rover, heard_rover),
        )
        out = uav.pipeline.step(inputs)
        self.link.report_mode(uav.spec.id, out.mode, out.estimate, rover.t_s)
        for transition in out.transitions:
            self._on_transition(uav, transition)
        if out.setpoint is not None:
            uav.setpoint = out.setpoint
        truth = relative_estimate(rover, telemetry)
        tr = uav.trace
        tr.t_s.append(rover.t_s)
        tr.position_m.append(telemetry.position_m)
        tr.rel_position_m.append(truth.rel_position_m)
        tr.rel_velocity_mps.append(truth.rel_velocity_mps)
        tr.mode.append(out.mode.value)

    @staticmethod
    def _rover_known(
        uav: EmulatedUav, truth: RoverState, heard: RoverState | None
    ) -> RoverState | None:
        """What this UAV's estimator is given of the rover besides its camera.

        truth: the ground truth (a debugging aid); cooperative: what the link
        carried (DBC-quantised, None once stale); vision: nothing.
        """
        if uav.estimator == "truth":
            return truth
        if uav.estimator == "cooperative":
            return heard
        return None

    def _on_transition(self, uav: EmulatedUav, transition: ModeTransition) -> None:
        uav.trace.transitions.append(transition)
        if transition.from_mode is FlightMode.LAND and transition.to_mode is FlightMode.HOVER_TRACK:
            uav.result.aborts += 1
        if transition.to_mode is FlightMode.TAKEOFF:
            uav.on_pad = False
        if transition.to_mode is FlightMode.ABORTED:
            uav.finished = True  # it reports ABORTED this cycle: the rover moves it back
            uav.result.outcome = "aborted"
            uav.result.reason = f"landing aborted: {transition.reason}"

    def _physics(
        self, uav: EmulatedUav, wind_index: int, rover_now: Callable[[], RoverState], dt: float
    ) -> None:
        """One physics step; ``rover_now()`` is the rover at the step's end, asked only if needed.

        Most steps of a flight need no rover at all (the UAV is above the pad's
        surface, nothing to carry or touch), and evaluating the path 200 times a
        second was a tenth of a truth run.
        """
        if uav.finished:
            return
        if uav.on_pad:
            rover = rover_now()
            uav.airframe.rest_on(rover.position_m[2], np.array(rover.velocity_mps))
            c, s = math.cos(rover.heading_rad), math.sin(rover.heading_rad)
            ox, oy = uav.pad_offset_m
            state = uav.airframe.state
            state.position_m[0] = rover.position_m[0] + c * ox - s * oy
            state.position_m[1] = rover.position_m[1] + s * ox + c * oy
            return
        previous_z = float(uav.airframe.state.position_m[2])
        wind = self.winds[wind_index].step(dt)
        uav.airframe.step(uav.setpoint, wind, dt)
        state = uav.airframe.state
        z = float(state.position_m[2])
        if z > self._pad_top_m and z > 0.0:
            return  # nothing to touch: detect_contact's own first test, without the rover
        rover = rover_now()
        contact = detect_contact(
            rover.t_s,
            state.position_m,
            state.velocity_mps,
            rover,
            self.scenario.rover.pad_size_m,
            self.scenario.vehicle.max_touchdown_speed_mps,
            previous_z,
        )
        leaving = uav.pipeline.mode in (FlightMode.TAKEOFF, FlightMode.GOAL)
        if contact is not None and not leaving:
            self._on_contact(uav, contact, rover)

    def _on_contact(self, uav: EmulatedUav, contact: Contact, rover: RoverState) -> None:
        result = uav.result
        uav.trace.contact = contact
        if result.touchdown_offset_m is None:
            result.outcome = contact.kind.value
            result.touchdown_offset_m = contact.offset_m
            result.touchdown_error_m = contact.error_m
            result.touchdown_rel_speed_mps = contact.rel_speed_mps
            result.time_to_land_s = contact.t_s
            result.landed = contact.kind is ContactKind.LANDED
            if not result.landed:
                result.reason = {
                    ContactKind.HARD_LANDING: "touched the pad faster than the limit",
                    ContactKind.HIT_ROVER: "hit the rover outside the pad",
                    ContactKind.OFF_PAD: "touched the ground off the pad",
                }.get(contact.kind, "")
        if contact.kind is ContactKind.LANDED:
            # The companion sees "landed" in its telemetry and reports LANDED; a UAV
            # without a goal then holds the pad for good, as it would on a real rover.
            uav.on_pad = True
            uav.pad_offset_m = contact.offset_m
            if uav.spec.id not in self.landed_order:
                self.landed_order.append(uav.spec.id)
        else:
            # A failed touchdown ends this UAV's run. Scoring the others needs the
            # pad free, so it leaves the schedule (reported as DONE) — a simplification:
            # a UAV wrecked on a real pad would block it.
            uav.finished = True
            self.link.report(uav.spec.id, UavPhase.DONE, contact.t_s)

    def _update_separation(self) -> None:
        airborne = [u for u in self.uavs if u.airborne]
        for i, a in enumerate(airborne):
            for b in airborne[i + 1 :]:
                d = float(np.linalg.norm(a.airframe.state.position_m - b.airframe.state.position_m))
                self.min_separation_m = min(self.min_separation_m, d)

    def _done(self) -> bool:
        for uav in self.uavs:
            if uav.finished:
                continue
            if uav.result.touchdown_offset_m is None:
                return False
            if uav.spec.goal_m is not None and uav.pipeline.mode is not FlightMode.GOAL:
                return False
        return True

    def run(self) -> tuple[RunResult, RunTrace]:
        try:
            return self._run()
        finally:
            self.link.close()

    def _run(self) -> tuple[RunResult, RunTrace]:
        wall_start = time.perf_counter()
        sim = self.scenario.sim
        dt = sim.physics_dt_s
        steps_per_control = max(1, round(1.0 / (sim.control_rate_hz * dt)))
        max_steps = math.ceil(self.scenario.max_time_s / dt)
        step = 0
        t_s = 0.0
        rover_next = self.rover_motion.state_at(0.0)
        while step < max_steps:
            t_s = step * dt
            rover = rover_next
            if step % steps_per_control == 0:
                flag = self._landing_flag(rover)
                for uav in self.uavs:
                    if not uav.finished:
                        self._control(uav, rover, flag)
                self._update_separation()
                self.trace.t_s.append(t_s)
                self.trace.rover_position_m.append(rover.position_m)
                self.trace.rover_heading_rad.append(rover.heading_rad)
                self.trace.landing_safe.append(flag.safe)
                if self._done():
                    break
            step += 1
            rover_next_at = _RoverAt(self.rover_motion, step * dt)
            for index, uav in enumerate(self.uavs):
                self._physics(uav, index, rover_next_at, dt)
                uav.capture(step * dt, rover_next_at)
            if (step % steps_per_control == 0) or step >= max_steps:
                rover_next = rover_next_at()
        for uav in self.uavs:
            if uav.result.touchdown_offset_m is None and uav.result.outcome == "timeout":
                limit = self.scenario.max_time_s
                uav.result.reason = f"no touchdown within max_time_s = {limit:g} s"
        result = RunResult(
            scenario=self.scenario.name,
            mode="fast",
            estimator=self.estimator,
            seed=self.scenario.seed,
            sim_time_s=round(t_s, 6),
            wall_time_s=time.perf_counter() - wall_start,
            uavs=[u.result for u in self.uavs],
            landing_order=list(self.landed_order),
            min_separation_m=None if len(self.uavs) < 2 else self.min_separation_m,
        )
        return result, self.trace


def run_fast(scenario: Scenario, estimator: str | None = None) -> tuple[RunResult, RunTrace]:
    """One fast-mode run, with OpenCV single-threaded while it lasts.

    A fast run's OpenCV calls are many and small (a 640×480 frame, a region
    of it): waking OpenCV's thread pool for each cost more wall time than it
    saved and half again the CPU time, measured — and a campaign already runs
    one process per core. The caller's setting is restored afterwards. Only
    speed depends on it: the results with one thread and with two were the
    same bit for bit (every scenario compared).
    """
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        return FastRun(scenario, estimator).run()
    finally:
        cv2.setNumThreads(threads)
