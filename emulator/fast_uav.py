"""One UAV in fast mode: its airframe and PX4 (emulated), its companion (real), its pilot.

The vehicle is ``Px4Autopilot`` — PX4's modes, failsafes and position
control over the point mass, stepped on the simulated clock — so fast mode
meets the same autopilot as hil, minus the MAVLink bytes. The companion is
``FlightCycle``: the landing pipeline under the safety supervisor, exactly
as ``companion run`` drives it; its commands reach the autopilot as calls
and their results come back at once (what an ACK would say). The pilot
(``Pilot``) does what an operator does at the field: switches the RC to
Offboard once the companion's stream is up, and, when the scenario says so,
takes the vehicle back. Faults enter at these edges only.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from companion.approach.intercept import InterceptConfig
from companion.control.attitude_mapping import AttitudeLimits
from companion.control.error_state import Station
from companion.control.landing_controller import ControllerConfig
from companion.estimation.estimator_factory import build_estimator, vision_config
from companion.flight_cycle import Decision, FlightCycle
from companion.landing.automaton import AutomatonConfig
from companion.messages import CameraFrame, LandingFlag, RoverState, VehicleTelemetry
from companion.pipeline import LandingPipeline, PipelineConfig
from companion.safety.supervisor import (
    Command,
    Engagement,
    FlightSupervisor,
    SupervisorConfig,
)
from companion.safety.watchdog import Ages
from emulator.camera_renderer import CameraRenderer
from emulator.faults.schedule import FaultSpec
from emulator.pilot import Pilot
from emulator.px4 import modes
from emulator.px4.autopilot import Px4Autopilot
from emulator.px4.world import SurfaceSample
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.realism.uav_realism import UavRealism
from emulator.run_trace import UavTrace
from emulator.scenario import Scenario, UavSpec

MAV_RESULT_ACCEPTED = 0
PX4_LANDING_MODES = (modes.AUTO_LAND, modes.AUTO_RTL)
GROUNDED_AFTER_S = 5.0
"""An operator who cannot engage a UAV within this long has a grounded UAV."""


def start_state(spec: UavSpec, rover: RoverState) -> QuadrotorState:
    """Hovering at ``offset_m`` in the rover's frame at t = 0, facing the rover's heading."""
    c, s = math.cos(rover.heading_rad), math.sin(rover.heading_rad)
    ox, oy, oz = spec.offset_m
    position = np.array(
        [rover.position_m[0] + c * ox - s * oy, rover.position_m[1] + s * ox + c * oy, oz]
    )
    return QuadrotorState(position, np.zeros(3), yaw_rad=rover.heading_rad)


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
        intercept=InterceptConfig(drag_per_s=vehicle.drag_per_s),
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


def supervisor_config(spec: UavSpec, scenario: Scenario) -> SupervisorConfig:
    """The service's defaults (engage by the pilot's RC), this UAV's goal."""
    return SupervisorConfig(uav_id=spec.id, goal_m=spec.goal_m)


class EmulatedUav:
    def __init__(
        self,
        spec: UavSpec,
        scenario: Scenario,
        rover0: RoverState,
        estimator: str,
        camera_rng: np.random.Generator,
        wind: Callable[[float], np.ndarray],
        surface: Callable[[float, float, float], SurfaceSample],
        surface_top_m: float,
        realism: UavRealism | None = None,
    ) -> None:
        self.spec = spec
        self.estimator = estimator
        faults = scenario.faults
        self.faults = faults if faults.applies_to(spec.id) else FaultSpec()
        self.realism = realism
        start = start_state(spec, rover0)
        airframe = (
            PointMassQuadrotor(scenario.vehicle, start)
            if realism is None
            else realism.airframe(start, lambda x, y, t: surface(x, y, t).height_m, surface_top_m)
        )
        self.autopilot = Px4Autopilot(
            spec.id,
            airframe,
            surface=surface,
            wind=wind,
            start_airborne=True,
            start_mode=modes.POSCTL,
            surface_top_m=surface_top_m,
            estimate=None if realism is None else realism.estimate_fn(),
        )
        self.autopilot.refuse_arming = self.faults.arming_refused
        self.autopilot.refuse_offboard = self.faults.offboard_refused
        config = pipeline_config(spec, scenario)
        if realism is not None:
            config = realism.companion_config(config)
        self.cycle = FlightCycle(
            FlightSupervisor(supervisor_config(spec, scenario)),
            lambda: LandingPipeline(config, build_estimator(estimator, config)),
            scenario.vehicle.hover_thrust,
        )
        self.pilot = Pilot(self.faults.pilot_takeover_at_s)
        self.renderer: CameraRenderer | None = None
        if estimator in ("vision", "cooperative"):
            self.renderer = CameraRenderer(
                scenario.camera,
                scenario.disturbance,
                scenario.rover,
                camera_rng,
                field=None if realism is None else realism.field_camera,
            )
        self.frame_period_s = 1.0 / scenario.camera.rate_hz
        self.next_frame_t_s = 0.0
        self.pending_frame: CameraFrame | None = None
        self._last_frame: CameraFrame | None = None
        self.telemetry: VehicleTelemetry | None = None
        self.on_pad = False
        self.left_pad = False
        self.down = False
        self.engaged_ever = False
        self.previous_z_m = float(airframe.state.position_m[2])
        self.contacts_seen = 0
        self.last_decision: Decision | None = None
        self.trace_of = UavTrace()

    # ---------------------------------------------------------------- the camera

    def capture(self, t_s: float, rover_now: Callable[[], RoverState]) -> None:
        """The camera's shutter: a frame from the true pose now, handed over next cycle."""
        if self.renderer is None or t_s + 1e-9 < self.next_frame_t_s:
            return
        self.next_frame_t_s += self.frame_period_s
        if self.down or self.autopilot.landed:
            return
        camera = self.faults.camera(self.spec.id, t_s)
        if camera == "stopped":
            return
        if camera == "frozen" and self._last_frame is not None:
            # A frozen camera re-delivers its last buffer: the same pixels, a fresh stamp.
            last = self._last_frame
            self.pending_frame = CameraFrame(t_s, last.image_bgr, last.seq)
            return
        state = self.autopilot.state
        frame = self.renderer.render(
            t_s, state.position_m, state.roll_rad, state.pitch_rad, state.yaw_rad, rover_now()
        )
        if frame is not None:
            self.pending_frame = self._last_frame = frame

    def take_frame(self, t_s: float) -> CameraFrame | None:
        """The frame the companion gets this cycle (after the camera's latency, if any)."""
        frame, self.pending_frame = self.pending_frame, None
        delivery = None if self.realism is None else self.realism.delivery
        if delivery is None or not delivery.active:
            return frame
        if frame is not None:
            delivery.push(frame)
        return delivery.take(t_s)

    # ---------------------------------------------------------------- one companion cycle

    def control(
        self,
        t_s: float,
        flag: LandingFlag | None,
        rover: RoverState | None,
    ) -> Decision:
        """The pilot acts, then the companion runs one cycle on what it has."""
        autopilot = self.autopilot
        self.pilot.act(t_s, lambda mode: autopilot.rc_mode_switch(mode, t_s))
        if not self.faults.telemetry_lost(self.spec.id, t_s):
            self.telemetry = autopilot.telemetry(t_s)
        telemetry = self.telemetry
        ages = Ages(setpoint_s=0.0, telemetry_s=None if telemetry is None else t_s - telemetry.t_s)
        decision = self.cycle.step(t_s, telemetry, ages, self.take_frame(t_s), flag, rover)
        self._apply(t_s, decision)
        if self.cycle.supervisor.engagement is Engagement.ENGAGED:
            self.engaged_ever = True
        self.last_decision = decision
        return decision

    def _apply(self, t_s: float, decision: Decision) -> None:
        if decision.setpoint is not None:
            self.autopilot.offboard_attitude(t_s, decision.setpoint)
        command = decision.command
        while command is not None:
            result = self._execute(command, t_s)
            follow = self.cycle.command_done(
                t_s, command, result == MAV_RESULT_ACCEPTED, f"MAV_RESULT {result}"
            )
            command = follow.command

    def _execute(self, command: Command, t_s: float) -> int:
        ap = self.autopilot
        if command is Command.OFFBOARD:
            return ap.set_mode(modes.OFFBOARD, t_s)
        if command is Command.HOLD:
            return ap.hold()
        if command is Command.LAND:
            return ap.land()
        if command is Command.ARM:
            return ap.arm(t_s=t_s)
        return ap.disarm()

    # ---------------------------------------------------------------- done?

    def settled(self, t_s: float) -> bool:
        """Nothing more will happen to this UAV's score."""
        if self.down:
            return True
        state = self.cycle.supervisor.engagement
        if state in (Engagement.ENGAGED, Engagement.ENGAGING):
            return False
        if state is Engagement.IDLE:
            return t_s >= GROUNDED_AFTER_S  # the operator could not engage it
        # Let go of: settled once PX4 has finished landing it, if it is landing it.
        return not (self.autopilot.mode in PX4_LANDING_MODES and not self.autopilot.landed)
