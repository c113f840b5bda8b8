"""The on-vehicle service: one asyncio loop wiring autopilot, camera, rover link and pipeline.

``python -m companion run --config FILE.toml`` runs ``FlightService``. It
connects to the autopilot and waits for its telemetry — and then commands
nothing until it is engaged: the pilot's RC switch to Offboard (PX4's
convention; the service streams a level hover setpoint while the vehicle is
airborne in the pilot's mode, so PX4 accepts the switch) or, when
``[engage] rover = true``, the rover's operator. It never arms or takes off
to start a flight. Who flies and every failure's safe action are the safety
supervisor's (``companion.safety``; README's fault table), run through
``companion.flight_cycle`` exactly as fast mode runs it.

The pipeline runs on its own thread, so a stalled cycle cannot stop the
independent watchdog timer from replacing MAVSDK's re-sent stale setpoint
with a hold-and-climb one, or handing the vehicle to PX4 Hold. Autopilot
commands run as their own tasks (each bounded by MAVSDK's timeout) so a
slow ACK never holds up the stream. When the supervisor says "send
nothing", MAVSDK's own re-sending is stopped too (the offboard plugin is
destroyed: no mode command), so after a pilot takeover not one more setpoint
leaves the companion. Every event that changes what the vehicle does is one
log line.

With ``[mission] output = "landing_target"`` the service never flies at all:
it is a precision-landing sensor, sending each fix of the pad as MAVLink
LANDING_TARGET for PX4's precision landing or ArduPilot's PLND.

The service runs until SIGTERM, staying idle between engagements (and after
a mission, a hand-over or a release), reporting its phase to the rover. On
SIGTERM it hands a vehicle it is flying to PX4 Hold (disarms on the pad);
one it has let go of gets no command at all.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import dataclasses
import json
import logging
import math
import threading
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path

from companion.estimation.estimator_factory import build_estimator
from companion.flight_cycle import Decision, FlightCycle
from companion.flight_log import RecordingPipeline
from companion.flight_log.foxglove_view import MapOrigin
from companion.messages import CameraFrame, VehicleTelemetry
from companion.offboard.landing_target import landing_target_fields
from companion.offboard.vehicle_link import VehicleLink, VehicleLinkError
from companion.pipeline import LandingPipeline
from companion.rover_client import RoverLinkClient
from companion.safety.supervisor import Command, FlightSupervisor
from companion.safety.watchdog import Ages
from companion.sensing.camera_source import CameraSource
from companion.service.config import ServiceConfig
from companion.service.flight_log_setup import flight_recorder
from rover_link.systemd_health import ServiceHealth, watchdog_interval_s
from rover_link.transports.base import TransportError

log = logging.getLogger("companion.service")

EXIT_OK, EXIT_FAILED = 0, 1
COMMAND_GRACE_S = 6.0
"""Upper bound for one autopilot command (MAVSDK gives up after ~2 s, the link after 5 s)."""
CAMERA_READ_TIMEOUT_S = 0.5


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


class FlightService:
    """One vehicle's companion: see the module docstring for who flies and the safe actions."""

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
        self.recorder = flight_recorder(config)
        if self.recorder is not None:  # cycles are recorded by each pipeline (one per engagement)
            self.recorder.capture_log_lines(clock)  # and the service's log lines, on /log
            recorder, uav_id = self.recorder, config.mission.uav_id  # and PX4's clock readings,
            vehicle.on_autopilot_time = lambda r: recorder.record_autopilot_time(uav_id, r)  # .ulg
            vehicle.on_geodetic_origin = lambda *lla: recorder.set_geodetic_origin(MapOrigin(*lla))
        self.cycle = FlightCycle(
            FlightSupervisor(config.supervisor_config()),
            self._new_pipeline,
            config.vehicle.hover_thrust,
        )
        self.period_s = 1.0 / config.mission.control_rate_hz
        self.latency = LatencyStats([])
        self.setpoints_sent = 0
        self.landing_targets_sent = 0
        self._executor = concurrent.futures.ThreadPoolExecutor(1, "pipeline")
        self._last_cycle_s: float | None = None
        self._frame: CameraFrame | None = None
        self._frame_rx_s: float | None = None
        self._streaming = False
        self._commands: set[asyncio.Task[None]] = set()
        self._camera_note: str | None = None

    def _new_pipeline(self) -> LandingPipeline:
        """A fresh pipeline for each engagement (recorded when the log is on)."""
        pipeline_config = self.config.pipeline_config()
        pipeline = LandingPipeline(
            pipeline_config, build_estimator(self.config.mission.estimator, pipeline_config)
        )
        if self.recorder is not None:  # records every cycle, on the pipeline's thread
            engagement = self.supervisor.engagements
            return RecordingPipeline(pipeline, self.recorder, engagement)  # type: ignore[return-value]
        return pipeline

    @property
    def supervisor(self) -> FlightSupervisor:
        return self.cycle.supervisor

    # ---------------------------------------------------------------- start-up

    async def _connect(self) -> None:
        v = self.config.vehicle
        await self.vehicle.connect(v.connect_timeout_s)
        await self.vehicle.wait_ready(v.ready_timeout_s)
        telemetry = self.vehicle.latest_telemetry()
        where = "unknown" if telemetry is None else f"{telemetry.position_m[2]:.1f} m"
        mode = "" if telemetry is None else telemetry.flight_mode
        log.info("autopilot ready (mode %s, height %s): idle until engaged", mode or "?", where)

    # ---------------------------------------------------------------- carrying out

    async def _carry_out(self, decision: Decision) -> None:
        """Send what the supervisor chose, start its command, log what changed."""
        for event in decision.events:
            log.warning("%s", event) if _is_warning(event) else log.info("%s", event)
        if decision.setpoint is not None:
            try:
                await self.vehicle.send_setpoint(decision.setpoint)
            except VehicleLinkError as exc:
                await self._carry_out(self.cycle.setpoint_failed(self.clock(), str(exc)))
                return
            self._streaming = True
            self.setpoints_sent += 1
        elif self._streaming and decision.command is not Command.HOLD:
            # Nothing to send: stop MAVSDK re-sending the last setpoint (no mode command).
            self._streaming = False
            await self.vehicle.stop_setpoints()
        if decision.command is not None:
            task = asyncio.create_task(self._command(decision.command), name="command")
            self._commands.add(task)
            task.add_done_callback(self._commands.discard)

    async def _command(self, command: Command) -> None:
        v = self.vehicle
        calls: dict[Command, Callable[[], Awaitable[None]]] = {
            Command.OFFBOARD: v.request_offboard,
            Command.HOLD: v.hold,
            Command.LAND: v.land,
            Command.ARM: v.arm,
            Command.DISARM: v.disarm,
        }
        if command in (Command.HOLD, Command.LAND):
            self._streaming = False  # hold() stops the stream itself; land() after a stop
            if command is Command.LAND:
                await v.stop_setpoints()
        log.info("autopilot command: %s", command.value)
        ok, detail = True, ""
        try:
            await asyncio.wait_for(calls[command](), COMMAND_GRACE_S)
        except (VehicleLinkError, TimeoutError) as exc:
            ok, detail = False, str(exc) or "no answer"
            log.error("autopilot command %s failed: %s", command.value, detail)
        await self._carry_out(self.cycle.command_done(self.clock(), command, ok, detail))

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

    def _ages(self, now: float, telemetry: VehicleTelemetry | None) -> Ages:
        return Ages(
            setpoint_s=None if self._last_cycle_s is None else now - self._last_cycle_s,
            telemetry_s=None if telemetry is None else now - telemetry.t_s,
            frame_s=None if self._frame_rx_s is None else now - self._frame_rx_s,
            uses_camera=self.camera is not None,
        )

    async def _control_loop(self) -> None:
        loop = asyncio.get_running_loop()
        next_s = loop.time()
        while True:
            await self._cycle()
            next_s += self.period_s
            delay = next_s - loop.time()
            if delay < -self.period_s:
                next_s = loop.time()
            await asyncio.sleep(max(0.0, delay))

    async def _cycle(self) -> None:
        telemetry = self.vehicle.latest_telemetry()
        flag = self.rover.latest_flag() if self.rover is not None else None
        rover_state = self.rover.latest_rover_state() if self.rover is not None else None
        frame, self._frame = self._frame, None
        now = self.clock()
        ages = self._ages(now, telemetry)
        ages = dataclasses.replace(ages, setpoint_s=0.0)  # this cycle is the fresh one
        loop = asyncio.get_running_loop()
        decision: Decision = await loop.run_in_executor(
            self._executor, self.cycle.step, now, telemetry, ages, frame, flag, rover_state
        )
        self._last_cycle_s = self.clock()
        await self._carry_out(decision)
        if decision.out is not None and decision.out.setpoint is not None and telemetry:
            self.latency.samples_s.append(self.clock() - telemetry.t_s)

    async def _landing_target_loop(self) -> None:
        """``output = "landing_target"``: never fly; send each fresh fix of the pad to PX4.

        The estimator runs exactly as when flying (on the pipeline's thread); a
        LANDING_TARGET goes out for every camera frame that gave a fix, for the
        autopilot's own precision landing. Nothing here can command the vehicle.
        """
        loop = asyncio.get_running_loop()
        config = self.config.pipeline_config()
        estimator = build_estimator(self.config.mission.estimator, config)
        home_height_m = getattr(self.vehicle, "home_height_m", 0.0)
        next_s = loop.time()
        while True:
            telemetry = self.vehicle.latest_telemetry()
            frame, self._frame = self._frame, None
            if telemetry is not None:
                rover = self.rover.latest_rover_state() if self.rover is not None else None
                estimate = await loop.run_in_executor(
                    self._executor, estimator.update, telemetry, frame, rover
                )
                self._last_cycle_s = self.clock()
                if frame is not None and estimate is not None and estimate.valid:
                    fields = landing_target_fields(
                        estimate,
                        telemetry,
                        round(self.clock() * 1e6),
                        home_height_m=home_height_m,
                    )
                    try:
                        await self.vehicle.send_landing_target(fields)
                        self.landing_targets_sent += 1
                    except VehicleLinkError as exc:
                        log.warning("LANDING_TARGET not sent: %s", exc)
            next_s += self.period_s
            await asyncio.sleep(max(0.0, next_s - loop.time()))

    async def _watchdog_loop(self) -> None:
        """Independent of the pipeline: acts only when its cycle is overdue; feeds systemd."""
        feed_period_s = watchdog_interval_s(1.0)
        last_feed_s = -math.inf
        limit = self.config.watchdog.max_setpoint_age_s
        while True:
            now = self.clock()
            telemetry = self.vehicle.latest_telemetry()
            ages = self._ages(now, telemetry)
            started = self._last_cycle_s is not None
            overdue = started and ages.setpoint_s is not None and ages.setpoint_s > limit
            if overdue:
                await self._carry_out(self.cycle.watch(now, telemetry, ages))
            note = self.cycle.supervisor.watchdog.camera_stalled(ages)
            if note != self._camera_note:
                (log.warning if note else log.info)("%s", note or "camera: frames again")
                self._camera_note = note
            healthy = started and not overdue and telemetry is not None and not self._stale(ages)
            state = self.supervisor.engagement.value
            status = f"{state}, {self._mode_text()}" + (", pipeline stalled" if overdue else "")
            if not healthy or now - last_feed_s >= feed_period_s:
                self.health.tick(healthy, status)
                if healthy:
                    last_feed_s = now
            await asyncio.sleep(self.period_s)

    def _stale(self, ages: Ages) -> bool:
        age = ages.telemetry_s
        return age is None or age > self.config.watchdog.max_telemetry_age_s

    def _mode_text(self) -> str:
        mode = self.cycle.mode
        return "no pipeline" if mode is None else mode.value

    async def _status_loop(self) -> None:
        assert self.rover is not None
        failing = False
        period = 1.0 / self.config.mission.status_rate_hz
        while True:
            try:
                await self.rover.report(self.cycle.phase())
            except TransportError as exc:
                if not failing:
                    log.warning("rover link: status report failed: %s", exc)
                failing = True
            else:
                failing = False
            await asyncio.sleep(period)

    # ---------------------------------------------------------------- the whole run

    async def run(self, stop: asyncio.Event) -> int:
        """Serve until ``stop`` is set; 1 when the autopilot could not be reached."""
        tasks: list[asyncio.Task[None]] = []
        status = EXIT_OK
        stopper = asyncio.create_task(stop.wait(), name="stop")
        try:
            starter = asyncio.create_task(self._connect(), name="connect")
            await asyncio.wait([starter, stopper], return_when=asyncio.FIRST_COMPLETED)
            if not starter.done():
                starter.cancel()
                with contextlib.suppress(asyncio.CancelledError, VehicleLinkError):
                    await starter
                log.info("stop requested during start-up")
                return EXIT_OK
            try:
                starter.result()
            except VehicleLinkError as exc:
                log.error("autopilot unavailable: %s (nothing was commanded)", exc)
                return EXIT_FAILED
            if self.rover is not None:
                self.rover.start()
            self.health.ready(f"idle until engaged, estimator {self.config.mission.estimator}")
            sensing_only = self.config.mission.output == "landing_target"
            tasks = [
                asyncio.create_task(
                    self._landing_target_loop() if sensing_only else self._control_loop(),
                    name="landing-target" if sensing_only else "control",
                ),
                asyncio.create_task(self._watchdog_loop(), name="watchdog"),
            ]
            if self.rover is not None:
                tasks.append(asyncio.create_task(self._status_loop(), name="status"))
            if self.camera is not None:
                tasks.append(asyncio.create_task(self._camera_loop(), name="camera"))
            done, _ = await asyncio.wait([stopper, *tasks], return_when=asyncio.FIRST_COMPLETED)
            if stopper in done:
                log.info("stop requested")
            else:
                for task in done:
                    task.result()  # a loop that ended on its own is a bug: let it show
            await self._leave()
        finally:
            self.health.stopping()
            for task in tasks:
                task.cancel()
            stopper.cancel()
            await asyncio.gather(stopper, *tasks, return_exceptions=True)
            if self._commands:
                await asyncio.wait(list(self._commands), timeout=COMMAND_GRACE_S)
            if self.rover is not None:
                await self.rover.stop()
            self._executor.shutdown(wait=False, cancel_futures=True)
            if self.recorder is not None:
                closer = threading.Thread(target=self._close_log, name="log-close", daemon=True)
                closer.start()
                await asyncio.to_thread(closer.join, COMMAND_GRACE_S)
        return status

    async def _leave(self) -> None:
        """SIGTERM: PX4 Hold (or disarm on the pad) if flying; nothing at all after letting go."""
        command = self.cycle.shutdown()
        if command is None:
            log.info("leaving: %s, no autopilot command", self.supervisor.engagement.value)
            if self._streaming:
                await self.vehicle.stop_setpoints()
            return
        log.info("leaving while flying: %s", command.value)
        await self._command(command)

    def _close_log(self) -> None:
        """Finish the log after the pipeline thread's last cycle, so no cycle races the close.

        On its own thread: a stalled cycle delays the log's summary, never the exit
        (the data is already flushed every 0.2 s and survives without it).
        """
        self._executor.shutdown(wait=True)
        if self.recorder is not None:
            self.recorder.close()

    def stats(self) -> dict[str, object]:
        supervisor = self.supervisor
        pipeline = self.cycle.pipeline
        return {
            "uav_id": self.config.mission.uav_id,
            "setpoints_sent": self.setpoints_sent,
            "landing_targets_sent": self.landing_targets_sent,
            "setpoint_latency_p50_ms": self.latency.percentile_ms(0.5),
            "setpoint_latency_p99_ms": self.latency.percentile_ms(0.99),
            "final_mode": None if pipeline is None else pipeline.mode.value,
            "engagement": supervisor.engagement.value,
            "engagements": supervisor.engagements,
            "engaged_by": supervisor.engaged_by,
            "reason": supervisor.reason.text,
            "abort_reason": "" if pipeline is None else pipeline.automaton.abort_reason,
            "events": list(supervisor.events),
            "link_refused": self._link_refused(),
        }

    def _link_refused(self) -> dict[str, int]:
        """What the rover-link receiver refused, by reason (SPEC §5.5's forged and replayed)."""
        stats = getattr(getattr(self.rover, "transport", None), "stats", None)
        if stats is None:
            return {}
        return {
            name: int(getattr(stats, name))
            for name in ("forged", "replayed", "stale", "role", "unknown_sender")
        }


def _is_warning(event: str) -> bool:
    """Engaging and finishing are news; everything else the supervisor says is a fault."""
    return not event.startswith(("engaged", "PX4 in Offboard", "done:", "camera live"))


def write_stats(service: FlightService, path: str | Path) -> None:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(service.stats(), indent=2) + "\n")
