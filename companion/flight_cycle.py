"""One control cycle of the companion: the landing pipeline (when engaged) under the supervisor.

The service (real time, MAVSDK) and the emulator's fast mode (simulated
clock, in-process autopilot) both run exactly this: each cycle the pipeline
flies — but only while the supervisor says the companion is engaged — and
the supervisor decides what goes to the autopilot (the pipeline's
setpoint, the priming stream, the watchdog's hold-and-climb, or nothing)
and which command to issue. Every new engagement starts a fresh pipeline
(automaton, controller and estimator from scratch): what the pipeline
learnt while someone else flew the vehicle is not to be trusted.

Frames pass the frozen-camera filter first (``sensing.frozen_camera``): a
re-delivered image is no fix.

The caller executes the command and reports its result with
``command_done``; ``watch`` is the supervisor alone, for the service's
independent watchdog timer while a pipeline cycle is stuck. The supervisor
is only ever touched under one lock, so the service may run ``step`` on its
pipeline thread and everything else on its event loop.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from companion.landing.uav_phase import phase_of
from companion.messages import (
    AttitudeSetpoint,
    CameraFrame,
    FlightMode,
    LandingFlag,
    RoverState,
    UavPhase,
    VehicleTelemetry,
)
from companion.pipeline import CycleInputs, CycleOutputs, LandingPipeline
from companion.safety.supervisor import (
    Command,
    Engagement,
    FlightSupervisor,
    Intent,
    MissionView,
    Send,
)
from companion.safety.watchdog import Ages
from companion.sensing.frozen_camera import FrozenCameraFilter


@dataclass(frozen=True)
class Decision:
    """What this cycle sends and commands; ``out`` is the pipeline's cycle (None when idle)."""

    setpoint: AttitudeSetpoint | None
    command: Command | None = None
    out: CycleOutputs | None = None
    events: tuple[str, ...] = field(default_factory=tuple)


def level_setpoint(t_s: float, yaw_rad: float, thrust: float) -> AttitudeSetpoint:
    return AttitudeSetpoint(t_s, 0.0, 0.0, yaw_rad, 0.0, thrust)


class FlightCycle:
    def __init__(
        self,
        supervisor: FlightSupervisor,
        new_pipeline: Callable[[], LandingPipeline],
        hover_thrust: float,
    ) -> None:
        self.supervisor = supervisor
        self.new_pipeline = new_pipeline
        self.hover_thrust = hover_thrust
        self.pipeline: LandingPipeline | None = None
        self._generation = 0
        self.last_out: CycleOutputs | None = None
        self._view: MissionView | None = None
        self.frames = FrozenCameraFilter()
        self._frozen = False
        self._lock = threading.Lock()

    @property
    def mode(self) -> FlightMode | None:
        """The automaton's mode, or None before the first engagement."""
        return None if self.pipeline is None else self.pipeline.mode

    def phase(self) -> UavPhase:
        """What the rover is told this UAV is doing."""
        out = self.last_out
        mission = UavPhase.APPROACHING if out is None else phase_of(out.mode, out.estimate)
        return self.supervisor.phase(mission)

    def _fly(self, inputs: CycleInputs) -> CycleOutputs:
        if self.pipeline is None or self._generation != self.supervisor.engagements:
            self.pipeline = self.new_pipeline()
            self._generation = self.supervisor.engagements
        out = self.pipeline.step(inputs)
        self.last_out = out
        self._view = self.pipeline.mission_view(out)
        return out

    def step(
        self,
        now_s: float,
        telemetry: VehicleTelemetry | None,
        ages: Ages,
        frame: CameraFrame | None = None,
        flag: LandingFlag | None = None,
        rover: RoverState | None = None,
    ) -> Decision:
        """One control cycle on what the companion has now (``telemetry`` may be stale)."""
        sup = self.supervisor
        events: list[str] = []
        if telemetry is not None:
            frame = self.frames.admit(frame, telemetry)
            if self.frames.frozen != self._frozen:
                self._frozen = self.frames.frozen
                events.append(
                    "camera frozen: repeated images dropped"
                    if self._frozen
                    else "camera live again"
                )
        out: CycleOutputs | None = None
        if sup.engagement is Engagement.ENGAGED and telemetry is not None:
            out = self._fly(CycleInputs(telemetry, flag, frame, rover))
        with self._lock:
            engagements = sup.engagements
            view = self._view if out is not None else None
            intent = sup.tick(now_s, telemetry, ages, view, flag)
            newly_engaged = sup.engagements != engagements
        if newly_engaged and telemetry is not None:
            out = self._fly(CycleInputs(telemetry, flag, frame, rover))
        return self._decide(now_s, intent, telemetry, out, events)

    def watch(self, now_s: float, telemetry: VehicleTelemetry | None, ages: Ages) -> Decision:
        """The supervisor alone (the pipeline is stuck): hold-and-climb or hand over."""
        with self._lock:
            intent = self.supervisor.tick(now_s, telemetry, ages, self._view)
        if intent.send is Send.PIPELINE:
            intent = Intent(Send.NOTHING, intent.command, intent.event)  # nothing fresh to send
        return self._decide(now_s, intent, telemetry, None)

    def command_done(self, now_s: float, command: Command, ok: bool, detail: str = "") -> Decision:
        with self._lock:
            intent = self.supervisor.command_done(now_s, command, ok, detail)
            telemetry = self.supervisor.last_telemetry
        if intent.send is Send.PIPELINE:
            intent = Intent(Send.NOTHING, intent.command, intent.event)
        return self._decide(now_s, intent, telemetry, None)

    def setpoint_failed(self, now_s: float, detail: str) -> Decision:
        with self._lock:
            intent = self.supervisor.setpoint_failed(detail)
            telemetry = self.supervisor.last_telemetry
        return self._decide(now_s, intent, telemetry, None)

    def shutdown(self) -> Command | None:
        with self._lock:
            return self.supervisor.shutdown()

    def _decide(
        self,
        now_s: float,
        intent: Intent,
        telemetry: VehicleTelemetry | None,
        out: CycleOutputs | None,
        events: list[str] | None = None,
    ) -> Decision:
        events = [*(events or ()), *(() if intent.event is None else (intent.event,))]
        yaw = 0.0 if telemetry is None else telemetry.yaw_rad
        on_pad = telemetry is not None and telemetry.landed
        setpoint: AttitudeSetpoint | None = None
        if intent.send is Send.PRIME:
            setpoint = level_setpoint(now_s, yaw, self.hover_thrust)
        elif intent.send is Send.HOLD_CLIMB:
            thrust = (
                0.0 if on_pad else self.supervisor.watchdog.hold_climb_thrust(self.hover_thrust)
            )
            setpoint = level_setpoint(now_s, yaw, thrust)
        elif intent.send is Send.PIPELINE:
            if out is not None and out.setpoint is not None:
                setpoint = out.setpoint
            else:
                setpoint = level_setpoint(now_s, yaw, 0.0)  # on the pad: idle thrust
        return Decision(setpoint, intent.command, out, tuple(events))
