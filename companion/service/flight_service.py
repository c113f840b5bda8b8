"""The on-vehicle service: one asyncio loop wiring autopilot, camera, rover link and pipeline.

``python -m companion run --config FILE.toml`` runs ``FlightService``. It
connects to the autopilot, checks it is healthy, arms and takes off when it
starts on the ground, starts offboard with a level hover setpoint, and then
streams the pipeline's attitude + thrust setpoints at the control rate until
the mission is done (landed without a goal, or arrived at the goal), or
SIGTERM asks it to stop.

The pipeline runs on its own thread, so a stalled cycle cannot stop the
independent watchdog tick (``app_watchdog``) from replacing MAVSDK's
re-sent stale setpoint with a hold-and-climb command, or handing the
vehicle to PX4's own Hold. Every event that changes what the vehicle does is
one log line. Safe actions, by cause:

* arming refused / take-off failed: stay (or land) on the ground, exit 1;
* offboard refused: leave the vehicle in the autopilot's Hold, exit 1;
* pipeline or camera stalled: hold-and-climb setpoints; longer than
  ``hold_timeout_s``, or telemetry stale: PX4 Hold, exit 1;
* rover link silent: the flag reads as None, so the automaton never descends
  (and aborts a descent above its commit height);
* SIGTERM: airborne → PX4 Hold; on the pad → disarm; exit 0.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import dataclasses
import enum
import json
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from companion.estimation.estimator_factory import build_estimator
from companion.flight_log import RecordingPipeline
from companion.landing.uav_phase import phase_of
from companion.messages import (
    AttitudeSetpoint,
    CameraFrame,
    FlightMode,
    TargetEstimate,
    UavPhase,
    VehicleTelemetry,
)
from companion.offboard.vehicle_link import VehicleLink, VehicleLinkError
from companion.pipeline import CycleInputs, CycleOutputs, LandingPipeline
from companion.rover_client import RoverLinkClient
from companion.safety.watchdog import Ages, ApplicationWatchdog, SafetyAction
from companion.sensing.camera_source import CameraSource
from companion.service.config import ServiceConfig
from companion.service.flight_log_setup import flight_recorder
from rover_link.systemd_health import ServiceHealth, watchdog_interval_s
from rover_link.transports.base import TransportError

log = logging.getLogger("companion.service")

EXIT_OK, EXIT_FAILED = 0, 1
COMMAND_GRACE_S = 6.0
"""Upper bound for one autopilot command at shutdown (MAVSDK gives up after ~2 s)."""
DISARM_AFTER_LANDED_S = 5.0
"""PX4 disarms by itself ~2 s after touchdown (COM_DISARM_LAND); if not, we do."""
CAMERA_READ_TIMEOUT_S = 0.5


class MissionEnd(Exception):  # noqa: N818 - the normal end of a flight, not an error
    """The flight is over; ``status`` is the service's exit status."""

    def __init__(self, status: int, why: str) -> None:
        super().__init__(why)
        self.status = status


class Stage(enum.Enum):
    STARTING = "starting"
    FLYING = "flying"
    HOLDING = "holding"
    DONE = "done"


@dataclass
class LatencyStats:
    """Telemetry receipt → setpoint handed to MAVSDK, one sample per pipeline setpoint."""

    samples_s: list[float]

    def percentile_ms(self, q: float) -> float | None:
        if not self.samples_s:
            return None
        ordered = sorted(self.samples_s)
        index = min(len(ordered) - 1, max(0, math.ceil(q * len(ordered)) - 1))
        return ordered[index] * 1000.0


def service_clock() -> Callable[[], float]:
    """CLOCK_MONOTONIC counted from now: the pipeline's time starts at 0 as in fast mode.

    The automaton's timers assume a clock that starts with the flight; the
    vehicle link, the rover client and the service must all share this one.
    """
    epoch_s = time.monotonic()

    def clock() -> float:
        return time.monotonic() - epoch_s

    clock.epoch_s = epoch_s  # type: ignore[attr-defined]
    return clock


def idle_setpoint(t_s: float, yaw_rad: float) -> AttitudeSetpoint:
    """Level, zero thrust: what a vehicle resting on the pad is sent (PX4 then disarms)."""
    return AttitudeSetpoint(t_s, 0.0, 0.0, yaw_rad, 0.0, 0.0)


class FlightService:
    """One vehicle's companion: see the module docstring for the flight and its safe actions."""

    def __init__(
        self,
        config: ServiceConfig,
        vehicle: VehicleLink,
        rover: RoverLinkClient | None,
        camera: CameraSource | None = None,
        *,
        health: ServiceHealth | None = None,
        clock: Callable[[], float] = time.monotonic,
        frame_time_offset_s: float = 0.0,
    ) -> None:
        self.config = config
        self.frame_time_offset_s = frame_time_offset_s
        self.vehicle = vehicle
        self.rover = rover
        self.camera = camera
        self.health = health or ServiceHealth()
        self.clock = clock
        pipeline_config = config.pipeline_config()
        self.pipeline = LandingPipeline(
            pipeline_config, build_estimator(config.mission.estimator, pipeline_config)
        )
        self.recorder = flight_recorder(config)
        if self.recorder is not None:  # records every cycle, on the pipeline's thread
            self.pipeline = RecordingPipeline(self.pipeline, self.recorder)  # type: ignore[assignment]
            self.recorder.capture_log_lines(clock)  # and the service's log lines, on /log
            recorder, uav_id = self.recorder, config.mission.uav_id  # and PX4's clock readings,
            vehicle.on_autopilot_time = lambda r: recorder.record_autopilot_time(uav_id, r)  # .ulg
        self.watchdog = ApplicationWatchdog(config.watchdog)
        self.period_s = 1.0 / config.mission.control_rate_hz
        self.stage = Stage.STARTING
        self.latency = LatencyStats([])
        self.setpoints_sent = 0
        self._executor = concurrent.futures.ThreadPoolExecutor(1, "pipeline")
        self._last_output_s: float | None = None
        self._frame: CameraFrame | None = None
        self._frame_rx_s: float | None = None
        self._action = SafetyAction.NONE
        self._rover_fresh: bool | None = None
        self._landed_since_s: float | None = None
        self._rearming = False
        self._yaw_rad = 0.0
        self._last_estimate: TargetEstimate | None = None

    # ---------------------------------------------------------------- start-up

    async def _start_flight(self) -> None:
        v = self.config.vehicle
        try:
            await self.vehicle.connect(v.connect_timeout_s)
            await self.vehicle.wait_ready(v.ready_timeout_s)
        except VehicleLinkError as exc:
            raise MissionEnd(EXIT_FAILED, f"autopilot unavailable: {exc}") from exc
        telemetry = self.vehicle.latest_telemetry()
        assert telemetry is not None
        self._yaw_rad = telemetry.yaw_rad
        if telemetry.landed:
            try:
                await self.vehicle.arm()
            except VehicleLinkError as exc:
                raise MissionEnd(
                    EXIT_FAILED, f"arming refused, staying disarmed on the ground: {exc}"
                ) from exc
            log.info("armed on the ground; taking off to %.1f m", v.takeoff_altitude_m)
            try:
                await self.vehicle.takeoff(v.takeoff_altitude_m, v.takeoff_timeout_s)
            except VehicleLinkError as exc:
                await self._quietly("land after failed take-off", self.vehicle.land)
                raise MissionEnd(EXIT_FAILED, f"take-off failed, landing: {exc}") from exc
        else:
            log.info("autopilot already airborne at %.1f m: no take-off", telemetry.position_m[2])
        initial = AttitudeSetpoint(self.clock(), 0.0, 0.0, self._yaw_rad, 0.0, v.hover_thrust)
        try:
            await self.vehicle.start_offboard(initial)
        except VehicleLinkError as exc:
            await self._quietly("hold after refused offboard", self.vehicle.hold)
            raise MissionEnd(
                EXIT_FAILED, f"offboard refused, vehicle left in autopilot Hold: {exc}"
            ) from exc
        self.stage = Stage.FLYING
        self._last_output_s = self.clock()  # the initial setpoint is the first command
        log.info("offboard started: streaming setpoints at %.0f Hz", 1.0 / self.period_s)

    async def _quietly(self, what: str, call: Callable[[], object]) -> None:
        """A safety command whose own failure must not hide the reason we are calling it."""
        try:
            await asyncio.wait_for(call(), COMMAND_GRACE_S)  # type: ignore[arg-type]
        except (VehicleLinkError, TimeoutError) as exc:
            log.error("%s failed: %s", what, exc)

    # ---------------------------------------------------------------- loops

    async def _camera_loop(self) -> None:
        assert self.camera is not None
        while True:
            frame = await self.camera.read(CAMERA_READ_TIMEOUT_S)
            if frame is not None:
                if self.frame_time_offset_s:
                    frame = dataclasses.replace(frame, t_s=frame.t_s - self.frame_time_offset_s)
                self._frame = frame
                self._frame_rx_s = self.clock()

    def _check_rover_link(self, fresh: bool) -> None:
        if fresh == self._rover_fresh:
            return
        if fresh:
            log.info("rover link: flag received, following the rover's landing schedule")
        elif self._rover_fresh is not None:
            log.warning(
                "rover link lost: no flag for > %.2f s; holding at the station, no descent",
                self.config.rover_link.max_age_s,
            )
        self._rover_fresh = fresh

    async def _control_loop(self) -> None:
        loop = asyncio.get_running_loop()
        next_s = loop.time()
        while True:
            telemetry = self.vehicle.latest_telemetry()
            if telemetry is not None:
                await self._cycle(telemetry)
            next_s += self.period_s
            delay = next_s - loop.time()
            if delay < -self.period_s:
                next_s = loop.time()
            await asyncio.sleep(max(0.0, delay))

    async def _cycle(self, telemetry: VehicleTelemetry) -> None:
        flag = self.rover.latest_flag() if self.rover is not None else None
        rover_state = self.rover.latest_rover_state() if self.rover is not None else None
        self._check_rover_link(flag is not None)
        inputs = CycleInputs(telemetry=telemetry, flag=flag, frame=self._frame, rover=rover_state)
        loop = asyncio.get_running_loop()
        out: CycleOutputs = await loop.run_in_executor(self._executor, self.pipeline.step, inputs)
        now = self.clock()
        self._last_output_s = now
        self._last_estimate = out.estimate
        self._yaw_rad = telemetry.yaw_rad
        for transition in out.transitions:
            log.info(
                "mode %s -> %s: %s",
                transition.from_mode.value,
                transition.to_mode.value,
                transition.reason,
            )
        await self._follow_mission(out, telemetry, now)
        if self._action is not SafetyAction.NONE:
            return  # the watchdog is flying the vehicle
        setpoint = (
            out.setpoint if out.setpoint is not None else idle_setpoint(now, telemetry.yaw_rad)
        )
        await self.vehicle.send_setpoint(setpoint)
        self.setpoints_sent += 1
        if out.setpoint is not None:
            self.latency.samples_s.append(self.clock() - telemetry.t_s)

    async def _follow_mission(
        self, out: CycleOutputs, telemetry: VehicleTelemetry, now: float
    ) -> None:
        mode = out.mode
        if mode is FlightMode.ABORTED:
            await self._quietly("PX4 Hold after abort", self.vehicle.hold)
            reason = self.pipeline.automaton.abort_reason or "landing aborted"
            raise MissionEnd(EXIT_FAILED, f"{reason}: vehicle handed to PX4 Hold")
        if mode is FlightMode.LANDED:
            if self._landed_since_s is None:
                self._landed_since_s = now
                log.info("touchdown: on the pad, thrust to idle")
            if self.config.mission.goal_m is None:
                if not telemetry.armed:
                    raise MissionEnd(EXIT_OK, "landed and disarmed: mission complete")
                if now - self._landed_since_s > DISARM_AFTER_LANDED_S:
                    log.info("still armed %.0f s after touchdown: disarming", DISARM_AFTER_LANDED_S)
                    await self.vehicle.disarm()
            return
        self._landed_since_s = None
        if mode is FlightMode.TAKEOFF and not telemetry.armed and not self._rearming:
            self._rearming = True
            try:
                log.info("taking off from the pad: re-arming (PX4 disarmed after touchdown)")
                await self.vehicle.arm()
            except VehicleLinkError as exc:
                raise MissionEnd(EXIT_FAILED, f"re-arming on the pad refused: {exc}") from exc
            finally:
                self._rearming = False
        goal = self.config.mission.goal_m
        if mode is FlightMode.GOAL and goal is not None:
            distance = math.dist(telemetry.position_m, goal)
            if distance <= self.config.mission.goal_radius_m:
                await self.vehicle.hold()
                raise MissionEnd(EXIT_OK, f"at the goal ({distance:.2f} m): handed to PX4 Hold")

    async def _watchdog_loop(self) -> None:
        feed_period_s = watchdog_interval_s(1.0)
        last_feed_s = -math.inf
        while True:
            now = self.clock()
            telemetry = self.vehicle.latest_telemetry()
            ages = Ages(
                setpoint_s=None if self._last_output_s is None else now - self._last_output_s,
                telemetry_s=None if telemetry is None else now - telemetry.t_s,
                frame_s=None if self._frame_rx_s is None else now - self._frame_rx_s,
                uses_camera=self.camera is not None,
            )
            verdict = self.watchdog.assess(now, ages)
            if verdict.action is not self._action:
                if verdict.action is SafetyAction.NONE:
                    log.info("watchdog: inputs fresh again, pipeline flies the vehicle")
                elif verdict.action is SafetyAction.HOLD_CLIMB:
                    log.warning("watchdog: %s: hold and climb", verdict.reason)
                self._action = verdict.action
            if verdict.action is SafetyAction.AUTOPILOT_HOLD:
                log.error("watchdog: %s: handing the vehicle to PX4 Hold", verdict.reason)
                self.stage = Stage.HOLDING
                await self._quietly("PX4 Hold", self.vehicle.hold)
                raise MissionEnd(EXIT_FAILED, f"watchdog: {verdict.reason}")
            if verdict.action is SafetyAction.HOLD_CLIMB:
                if self.pipeline.mode is FlightMode.LANDED:
                    setpoint = idle_setpoint(now, self._yaw_rad)  # never climb off the pad blind
                else:
                    setpoint = self.watchdog.hold_climb_setpoint(
                        now, self._yaw_rad, self.config.vehicle.hover_thrust
                    )
                await self.vehicle.send_setpoint(setpoint)
            healthy = verdict.action is SafetyAction.NONE
            if not healthy or now - last_feed_s >= feed_period_s:
                self.health.tick(healthy, f"{self.pipeline.mode.value}, {verdict.action.value}")
                if healthy:
                    last_feed_s = now
            await asyncio.sleep(self.period_s)

    async def _status_loop(self) -> None:
        assert self.rover is not None
        failing = False
        period = 1.0 / self.config.mission.status_rate_hz
        while True:
            phase = phase_of(self.pipeline.mode, self._last_estimate)
            try:
                await self.rover.report(phase)
            except TransportError as exc:
                if not failing:
                    log.warning("rover link: status report failed: %s", exc)
                failing = True
            else:
                failing = False
            await asyncio.sleep(period)

    # ---------------------------------------------------------------- the whole run

    async def run(self, stop: asyncio.Event) -> int:
        """Fly until the mission ends, a safe action ends it, or ``stop`` is set."""
        tasks: list[asyncio.Task[None]] = []
        status = EXIT_OK
        stopper = asyncio.create_task(stop.wait(), name="stop")
        try:
            starter = asyncio.create_task(self._start_flight(), name="start-flight")
            await asyncio.wait([starter, stopper], return_when=asyncio.FIRST_COMPLETED)
            if not starter.done():
                starter.cancel()
                with contextlib.suppress(asyncio.CancelledError, MissionEnd):
                    await starter
                log.info("stop requested during start-up")
                return EXIT_OK
            starter.result()
            if self.rover is not None:
                self.rover.start()
            self.health.ready(f"flying offboard, estimator {self.config.mission.estimator}")
            tasks = [
                asyncio.create_task(self._control_loop(), name="control"),
                asyncio.create_task(self._watchdog_loop(), name="watchdog"),
            ]
            if self.rover is not None:
                tasks.append(asyncio.create_task(self._status_loop(), name="status"))
            if self.camera is not None:
                tasks.append(asyncio.create_task(self._camera_loop(), name="camera"))
            done, _ = await asyncio.wait([stopper, *tasks], return_when=asyncio.FIRST_COMPLETED)
            if stopper in done:
                log.info("stop requested: leaving offboard safely")
                await self._leave_safely()
            else:
                for task in done:
                    task.result()  # raises MissionEnd or the failure
        except MissionEnd as end:
            status = end.status
            (log.info if status == EXIT_OK else log.error)("%s", end)
            if status == EXIT_OK and self.rover is not None:
                with contextlib.suppress(TransportError):
                    await self.rover.report(UavPhase.DONE)
        finally:
            self.stage = Stage.DONE
            self.health.stopping()
            for task in tasks:
                task.cancel()
            stopper.cancel()
            await asyncio.gather(stopper, *tasks, return_exceptions=True)
            if self.rover is not None:
                await self.rover.stop()
            self._executor.shutdown(wait=False, cancel_futures=True)
            if self.recorder is not None:
                closer = threading.Thread(target=self._close_log, name="log-close", daemon=True)
                closer.start()
                await asyncio.to_thread(closer.join, COMMAND_GRACE_S)
        return status

    def _close_log(self) -> None:
        """Finish the log after the pipeline thread's last cycle, so no cycle races the close.

        On its own thread: a stalled cycle delays the log's summary, never the exit
        (the data is already flushed every 0.2 s and survives without it).
        """
        self._executor.shutdown(wait=True)
        if self.recorder is not None:
            self.recorder.close()

    async def _leave_safely(self) -> None:
        telemetry = self.vehicle.latest_telemetry()
        if telemetry is not None and telemetry.landed:
            if telemetry.armed:
                await self._quietly("disarm on the pad", self.vehicle.disarm)
            log.info("on the ground: disarmed, offboard left")
            return
        await self._quietly("PX4 Hold", self.vehicle.hold)
        log.info("airborne: handed to PX4 Hold")

    def stats(self) -> dict[str, object]:
        return {
            "uav_id": self.config.mission.uav_id,
            "setpoints_sent": self.setpoints_sent,
            "setpoint_latency_p50_ms": self.latency.percentile_ms(0.5),
            "setpoint_latency_p99_ms": self.latency.percentile_ms(0.99),
            "final_mode": self.pipeline.mode.value,
        }


def write_stats(service: FlightService, path: str | Path) -> None:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(service.stats(), indent=2) + "\n")
