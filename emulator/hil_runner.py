"""hil mode: the real companion service and rover daemon fly emulated PX4s, in real time.

Nothing of the companion or the rover runs in this process. Here live only
what stands in for the physical world: the rover's motion, one
``EmulatedPx4`` per UAV (a MAVLink system on loopback UDP where MAVSDK
expects PX4), the pad as the surface those vehicles touch, and the scoring.
Started as separate processes, exactly as on the vehicles:

* ``rover_link`` daemon, hearing the rover's state from here over the
  HMAC-sealed UDP radio (``udp-state`` source) and broadcasting flag, queue
  and rover state to the UAVs over the same radio;
* one ``companion run`` per UAV, flying its vehicle through MAVSDK 4.

Configs are written from the scenario (``fast_runner.pipeline_config`` gives
each companion the station, limits and goal fast mode uses) into a work
directory, checked by the services' own validators as they start. Scoring is
fast mode's: ``touchdown.detect_contact`` on the true state at every physics
step, into the same ``RunResult``. Every child is stopped with SIGTERM (then
SIGKILL after a grace period) on success, failure or Ctrl-C, and every socket
here is closed before returning.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import secrets
import shutil
import signal
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.flight_log import FlightRecorder
from companion.flight_log.live_view import LiveView
from companion.messages import RoverState, VehicleTelemetry
from emulator.camera_renderer import CameraRenderer
from emulator.camera_stream import CameraStreamServer
from emulator.fast_runner import pipeline_config, start_state
from emulator.loopback_ports import free_udp_port
from emulator.mavlink_vehicle import EmulatedPx4, SurfaceSample
from emulator.quadrotor import PointMassQuadrotor
from emulator.recorded_run import EMULATOR_MAP_ORIGIN
from emulator.result import RunResult, UavResult
from emulator.rover_motion import RoverMotion
from emulator.scenario import Scenario, UavSpec
from emulator.touchdown import Contact, ContactKind, detect_contact
from emulator.wind import WindField
from rover_link.codec import ROVER_SEQ_BITS, RoverLinkCodec, SequenceCounter
from rover_link.transports.udp_radio import UdpRadioTransport, UdpSettings

log = logging.getLogger(__name__)

HIL_ESTIMATORS = ("truth", "cooperative", "vision")
CAMERA_ESTIMATORS = ("cooperative", "vision")
EMULATOR_SENDER_ID = 250
"""Radio sender id of the emulator's rover-state feed (the rover is 0, UAVs their ids)."""
PHYSICS_RATE_HZ = 200.0
ROVER_STATE_RATE_HZ = 50.0
STOP_GRACE_S = 8.0
START_GRACE_S = 30.0
"""Real time allowed, on top of the scenario's max_time_s, for processes to start."""
HOST = "127.0.0.1"


class HilError(RuntimeError):
    """The hil run could not be set up (a process would not start, a port would not bind)."""


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(float(value)) if isinstance(value, float) else str(value)


def toml_text(tables: dict[str, dict[str, Any]]) -> str:
    """A flat two-level TOML document (what both services' configs need)."""
    lines = []
    for name, table in tables.items():
        lines.append(f"[{name}]")
        lines.extend(f"{key} = {_toml_value(value)}" for key, value in table.items())
        lines.append("")
    return "\n".join(lines)


@dataclass(frozen=True)
class HilLog:
    """``--log`` in hil: each companion writes ``uav<ID>_<UTC start>.mcap`` into ``folder``.

    ``frame_rate_hz`` None keeps every frame (PNG), as ``--log-frame-rate all``.
    """

    folder: Path
    frame_rate_hz: float | None = 5.0
    max_size_mb: float | None = None

    def table(self) -> dict[str, Any]:
        table: dict[str, Any] = {
            "folder": str(self.folder.resolve()),
            "frame_rate_hz": "all" if self.frame_rate_hz is None else self.frame_rate_hz,
        }
        if self.max_size_mb is not None:
            table["max_size_mb"] = self.max_size_mb
        return table


def companion_tables(
    spec: UavSpec,
    scenario: Scenario,
    estimator: str,
    mavlink_port: int,
    radio_bind_port: int,
    daemon_port: int,
    key_hex: str,
    camera_port: int | None,
    log: HilLog | None = None,
    live: tuple[str, int] | None = None,
) -> dict[str, dict[str, Any]]:
    """The service config an integrator would write for this UAV (see companion/examples/)."""
    pc = pipeline_config(spec, scenario)
    limits = pc.controller.limits
    mission: dict[str, Any] = {
        "uav_id": spec.id,
        "estimator": estimator,
        "station_behind_m": pc.station.behind_m,
        "station_left_m": pc.station.left_m,
        "station_height_m": pc.station.height_m,
        "control_rate_hz": scenario.sim.control_rate_hz,
    }
    if pc.goal_m is not None:
        mission["goal_m"] = list(pc.goal_m)
    cam = scenario.camera
    tables: dict[str, dict[str, Any]] = {
        "vehicle": {
            "connection_url": f"udpin://{HOST}:{mavlink_port}",
            "system_id": spec.id,
            "connect_timeout_s": 20.0,
            "ready_timeout_s": 20.0,
            "hover_thrust": limits.hover_thrust,
            "max_tilt_deg": limits.max_tilt_deg,
        },
        "mission": mission,
        "vision": {
            "width_px": cam.width_px,
            "height_px": cam.height_px,
            "hfov_deg": cam.hfov_deg,
            "tilt_deg": cam.tilt_deg,
            "pad_height_m": scenario.rover.pad_height_m,
            "pixel_noise_px": scenario.disturbance.pixel_noise_px,
        },
        "rover_link": {
            "transport": "udp",
            "bind": f"{HOST}:{radio_bind_port}",
            "peers": [f"{HOST}:{daemon_port}"],
            "key_hex": key_hex,
            "max_age_s": 0.5,
        },
    }
    if camera_port is not None:
        tables["camera"] = {"kind": "emulator-stream", "host": HOST, "port": camera_port}
    if log is not None:
        tables["log"] = log.table()
    if live is not None:  # each companion serves its own view, on the runner's port + its id
        tables["live"] = {"enabled": True, "host": live[0], "port": live[1] + spec.id}
    return tables


def daemon_tables(
    scenario: Scenario, state_port: int, daemon_port: int, uav_ports: list[int], key_hex: str
) -> dict[str, dict[str, Any]]:
    landing = scenario.landing
    landing_table: dict[str, Any] = {
        "policy": landing.policy,
        "max_yaw_rate_dps": landing.max_yaw_rate_dps,
        "max_accel_mps2": landing.max_accel_mps2,
        "settle_s": landing.settle_s,
        "heading_tolerance_deg": landing.heading_tolerance_deg,
    }
    if landing.headings_deg is not None:
        landing_table["headings_deg"] = list(landing.headings_deg)
    return {
        "rover": {"source": "udp-state", "bind": f"{HOST}:{state_port}", "max_age_s": 0.5},
        "landing": landing_table,
        "queue": {
            "uav_ids": [u.id for u in scenario.uavs],
            "landing_timeout_s": scenario.max_time_s,
        },
        "link": {
            "transport": "udp",
            "bind": f"{HOST}:{daemon_port}",
            "peers": [f"{HOST}:{p}" for p in uav_ports],
            "key_hex": key_hex,
            "max_age_s": 0.5,
        },
        "broadcast": {"rate_hz": ROVER_STATE_RATE_HZ},
    }


@dataclass
class HilUav:
    spec: UavSpec
    vehicle: EmulatedPx4
    result: UavResult
    process: asyncio.subprocess.Process | None = None
    on_pad: bool = False
    left_pad: bool = False
    finished: bool = False
    previous_z_m: float = 0.0
    stats_path: Path | None = None
    log_path: Path | None = None
    exit_status: int | None = None
    contact: Contact | None = None
    contacts_seen: int = 0
    renderer: CameraRenderer | None = None
    camera: CameraStreamServer | None = None
    extra: dict[str, Any] = field(default_factory=dict)


class HilRun:
    """One hil run: ``await run()`` returns the result JSON dict (fast mode's plus hil keys)."""

    def __init__(
        self,
        scenario: Scenario,
        estimator: str | None = None,
        workdir: Path | None = None,
        log: HilLog | None = None,
        live: tuple[str, int] | None = None,
    ) -> None:
        self.scenario = scenario
        self.log = log
        self.live = live  # (host, port): the truth here, companion i on port + i
        self._truth: FlightRecorder | None = None
        self.truth_path: Path | None = None
        self.estimator = estimator or scenario.estimator
        if self.estimator not in HIL_ESTIMATORS:
            raise HilError(f"estimator {self.estimator!r} is not available in hil mode")
        self.motion = RoverMotion(scenario.rover)
        self._own_workdir = workdir is None
        self.workdir = workdir or Path(tempfile.mkdtemp(prefix="coopland-hil-"))
        self.key_hex = secrets.token_hex(32)
        self.codec = RoverLinkCodec()
        self.rover_seq = SequenceCounter(ROVER_SEQ_BITS)
        self.uavs: list[HilUav] = []
        self.daemon: asyncio.subprocess.Process | None = None
        self.landing_order: list[int] = []
        self.min_separation_m = math.inf
        self._t0 = 0.0
        self._rover: RoverState = self.motion.state_at(0.0)
        self._state_link: UdpRadioTransport | None = None
        self._processes: list[asyncio.subprocess.Process] = []

    # ---------------------------------------------------------------- the world

    def now_s(self) -> float:
        """Scenario time: seconds since the rover started moving."""
        return time.monotonic() - self._t0

    def _surface(self, x_m: float, y_m: float, t_s: float) -> SurfaceSample:
        """The pad (a square on the rover at pad height) or the ground around it."""
        rover = self._rover
        dx, dy = x_m - rover.position_m[0], y_m - rover.position_m[1]
        c, s = math.cos(rover.heading_rad), math.sin(rover.heading_rad)
        fwd, left = c * dx + s * dy, -s * dx + c * dy
        half = self.scenario.rover.pad_size_m / 2.0
        if abs(fwd) <= half and abs(left) <= half:
            w = rover.yaw_rate_radps
            vx, vy, vz = rover.velocity_mps
            return SurfaceSample(rover.position_m[2], (vx - w * dy, vy + w * dx, vz))
        return SurfaceSample(0.0)

    def _make_vehicle(self, spec: UavSpec, port: int, seed: np.random.SeedSequence) -> EmulatedPx4:
        airframe = PointMassQuadrotor(self.scenario.vehicle, start_state(spec, self._rover))
        wind = WindField(self.scenario.disturbance, np.random.default_rng(seed))
        return EmulatedPx4(
            spec.id,
            port,
            airframe,
            surface=self._surface,
            wind=wind.step,
            clock=time.monotonic,
            self_stepping=False,
        )

    def _score(self, uav: HilUav, t_s: float) -> None:
        state = uav.vehicle.state
        z = float(state.position_m[2])
        previous, uav.previous_z_m = uav.previous_z_m, z
        if uav.finished:
            return
        if uav.on_pad:
            if z > self._rover.position_m[2] + 0.3:
                uav.on_pad, uav.left_pad = False, True  # took off again for its goal
            return
        if uav.left_pad:
            return  # only the first landing is scored, as in fast mode
        # The vehicle clamps its velocity to the surface's on contact: score the one before.
        records = uav.vehicle.contacts
        fresh = len(records) > uav.contacts_seen
        uav.contacts_seen = len(records)
        velocity = np.array(records[-1].velocity_mps) if fresh else state.velocity_mps
        contact = detect_contact(
            t_s,
            state.position_m,
            velocity,
            self._rover,
            self.scenario.rover.pad_size_m,
            self.scenario.vehicle.max_touchdown_speed_mps,
            previous,
        )
        if contact is None:
            return
        result = uav.result
        uav.contact = contact
        result.outcome = contact.kind.value
        result.touchdown_offset_m = contact.offset_m
        result.touchdown_error_m = contact.error_m
        result.touchdown_rel_speed_mps = contact.rel_speed_mps
        result.time_to_land_s = contact.t_s
        result.landed = contact.kind is ContactKind.LANDED
        if contact.kind in (ContactKind.LANDED, ContactKind.HARD_LANDING):
            uav.on_pad = True
            self.landing_order.append(uav.spec.id)
            if contact.kind is ContactKind.HARD_LANDING:
                result.reason = "touched the pad faster than the limit"
        else:
            uav.finished = True
            result.reason = {
                ContactKind.HIT_ROVER: "hit the rover outside the pad",
                ContactKind.OFF_PAD: "touched the ground off the pad",
            }.get(contact.kind, "")
        log.info(
            "uav %d: %s at t=%.2f s, error %.3f m",
            uav.spec.id,
            contact.kind.value,
            t_s,
            contact.error_m,
        )

    def _true_telemetry(self, t_s: float) -> dict[int, VehicleTelemetry]:
        """Each airframe as it really is, for the ground-truth log."""
        return {
            u.spec.id: u.vehicle.airframe.telemetry(
                t_s, armed=u.vehicle.armed, landed=u.vehicle.landed
            )
            for u in self.uavs
        }

    def _separation(self) -> None:
        airborne = [u for u in self.uavs if not u.on_pad and not u.finished]
        for i, a in enumerate(airborne):
            for b in airborne[i + 1 :]:
                d = float(np.linalg.norm(a.vehicle.state.position_m - b.vehicle.state.position_m))
                self.min_separation_m = min(self.min_separation_m, d)

    async def _world_loop(self, stop: asyncio.Event) -> None:
        """Rover motion, vehicle physics, scoring at 200 Hz; rover state to the daemon at 50 Hz."""
        assert self._state_link is not None
        loop = asyncio.get_running_loop()
        period = 1.0 / PHYSICS_RATE_HZ
        state_every = max(1, round(PHYSICS_RATE_HZ / ROVER_STATE_RATE_HZ))
        tick = 0
        wake = loop.time()
        while not stop.is_set():
            t = self.now_s()
            self._rover = self.motion.state_at(t)
            for uav in self.uavs:
                uav.vehicle.advance_to(time.monotonic())
                self._score(uav, t)
            self._separation()
            if tick % state_every == 0:
                if self._truth is not None:
                    self._truth.record_truth(t, rover=self._rover, uavs=self._true_telemetry(t))
                frames = self.codec.encode_rover_state(self._rover, self.rover_seq.next())
                with contextlib.suppress(Exception):
                    await self._state_link.send_all(frames)
            tick += 1
            if self._done() or t > self.scenario.max_time_s:
                return
            wake += period
            delay = wake - loop.time()
            if delay < -0.25:
                wake = loop.time()
            await asyncio.sleep(max(0.0, delay))

    async def _camera_loop(self, uav: HilUav) -> None:
        """Render what the UAV's camera sees at its frame rate and serve it (vision in hil).

        Frames are stamped with their capture time on CLOCK_MONOTONIC, the clock
        every process on this machine shares; the companion converts to its own.
        """
        assert uav.renderer is not None and uav.camera is not None
        loop = asyncio.get_running_loop()
        period = 1.0 / self.scenario.camera.rate_hz
        wake = loop.time()
        while True:
            s = uav.vehicle.state
            frame = uav.renderer.render(
                time.monotonic(), s.position_m, s.roll_rad, s.pitch_rad, s.yaw_rad, self._rover
            )
            if frame is not None:
                uav.camera.publish(frame)
            wake += period
            delay = wake - loop.time()
            if delay < -period:
                wake = loop.time()
            await asyncio.sleep(max(0.0, delay))

    def _done(self) -> bool:
        for uav in self.uavs:
            if uav.finished:
                continue
            if uav.result.touchdown_offset_m is None:
                if uav.process is not None and uav.process.returncode is not None:
                    uav.finished = True  # its companion gave up: no landing will come
                    uav.result.reason = f"companion exited with status {uav.process.returncode}"
                    continue
                return False
            # Let the companion finish by itself (disarmed on the pad, or at its goal).
            if uav.process is not None and uav.process.returncode is None:
                settled = uav.spec.goal_m is None and self.now_s() > uav.result.time_to_land_s + 8.0
                if not settled:
                    return False
        return True

    # ---------------------------------------------------------------- processes

    async def _spawn(self, name: str, *args: str) -> asyncio.subprocess.Process:
        log_file = (self.workdir / f"{name}.log").open("wb")
        try:
            process = await asyncio.create_subprocess_exec(
                sys.executable,
                *args,
                stdin=asyncio.subprocess.DEVNULL,
                stdout=log_file,
                stderr=log_file,
            )
        finally:
            log_file.close()
        self._processes.append(process)
        return process

    async def _stop_processes(self) -> None:
        alive = [p for p in self._processes if p.returncode is None]
        for p in alive:
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(signal.SIGTERM)
        for p in alive:
            try:
                await asyncio.wait_for(p.wait(), STOP_GRACE_S)
            except TimeoutError:
                log.warning("pid %d ignored SIGTERM for %.0f s: killing it", p.pid, STOP_GRACE_S)
                with contextlib.suppress(ProcessLookupError):
                    p.kill()
                await p.wait()

    # ---------------------------------------------------------------- the run

    async def run(self, stop: asyncio.Event | None = None) -> dict[str, Any]:
        stop = stop or asyncio.Event()
        wall_start = time.perf_counter()
        scenario = self.scenario
        self._t0 = time.monotonic()
        seeds = np.random.SeedSequence(scenario.seed).spawn(len(scenario.uavs))
        mav_ports = [free_udp_port() for _ in scenario.uavs]
        radio_ports = [free_udp_port() for _ in scenario.uavs]
        daemon_port, state_port = free_udp_port(), free_udp_port()
        world: asyncio.Task[None] | None = None
        cameras: list[asyncio.Task[None]] = []
        try:
            self._state_link = await UdpRadioTransport.open(
                UdpSettings(
                    bind=(HOST, 0),
                    peers=((HOST, state_port),),
                    key=bytes.fromhex(self.key_hex),
                    sender_id=EMULATOR_SENDER_ID,
                )
            )
            daemon_toml = self.workdir / "rover.toml"
            daemon_toml.write_text(
                toml_text(
                    daemon_tables(scenario, state_port, daemon_port, radio_ports, self.key_hex)
                )
            )
            self.daemon = await self._spawn(
                "rover-daemon",
                "-m",
                "rover_link",
                "daemon",
                "--config",
                str(daemon_toml),
            )
            for spec, mav_port, radio_port, seed in zip(
                scenario.uavs, mav_ports, radio_ports, seeds, strict=True
            ):
                vehicle = self._make_vehicle(spec, mav_port, seed)
                uav = HilUav(spec, vehicle, UavResult(id=spec.id))
                uav.previous_z_m = float(vehicle.state.position_m[2])
                self.uavs.append(uav)
                await vehicle.start()
                camera_port = None
                if self.estimator in CAMERA_ESTIMATORS:
                    uav.renderer = CameraRenderer(
                        scenario.camera,
                        scenario.disturbance,
                        scenario.rover,
                        np.random.default_rng(seed.spawn(1)[0]),
                    )
                    uav.camera = CameraStreamServer(HOST, 0)
                    await uav.camera.start()
                    camera_port = uav.camera.port
                config = self.workdir / f"companion-{spec.id}.toml"
                tables = companion_tables(
                    spec,
                    scenario,
                    self.estimator,
                    mav_port,
                    radio_port,
                    daemon_port,
                    self.key_hex,
                    camera_port,
                    self.log,
                    self.live,
                )
                config.write_text(toml_text(tables))
                uav.stats_path = self.workdir / f"companion-{spec.id}-stats.json"
                uav.process = await self._spawn(
                    f"companion-{spec.id}",
                    "-m",
                    "companion",
                    "run",
                    "--config",
                    str(config),
                    "--stats-json",
                    str(uav.stats_path),
                )
            if self.log is not None or self.live is not None:
                stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
                if self.log is not None:
                    self.truth_path = self.log.folder / f"truth_{stamp}.mcap"
                self._truth = FlightRecorder(
                    self.truth_path,
                    live=None if self.live is None else LiveView(*self.live, name="coopland hil"),
                    geodetic_origin=EMULATOR_MAP_ORIGIN,
                    clock_description=(
                        "hil: seconds since the rover started (CLOCK_MONOTONIC minus the start); "
                        "each companion's own log counts from its service start"
                    ),
                    frame_rate_hz=0,
                )
            self._t0 = time.monotonic()  # the rover starts once every process is launched
            world = asyncio.create_task(self._world_loop(stop), name="hil-world")
            cameras = [
                asyncio.create_task(self._camera_loop(u), name=f"hil-camera-{u.spec.id}")
                for u in self.uavs
                if u.camera is not None
            ]
            stopper = asyncio.create_task(stop.wait())
            await asyncio.wait([world, stopper], return_when=asyncio.FIRST_COMPLETED)
            stopper.cancel()
            if world.done():
                world.result()
        finally:
            if world is not None and not world.done():
                world.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await world
            for task in cameras:
                task.cancel()
            await asyncio.gather(*cameras, return_exceptions=True)
            await self._stop_processes()
            for uav in self.uavs:
                await uav.vehicle.stop()
                if uav.camera is not None:
                    await uav.camera.stop()
            if self._state_link is not None:
                await self._state_link.close()
            if self._truth is not None:
                self._truth.close()
        sim_time = self.now_s()
        return self._result(sim_time, time.perf_counter() - wall_start)

    def _result(self, sim_time_s: float, wall_time_s: float) -> dict[str, Any]:
        for uav in self.uavs:
            if uav.result.touchdown_offset_m is None and not uav.result.reason:
                uav.result.reason = (
                    f"no touchdown within max_time_s = {self.scenario.max_time_s:g} s"
                )
        result = RunResult(
            scenario=self.scenario.name,
            mode="hil",
            estimator=self.estimator,
            seed=self.scenario.seed,
            sim_time_s=round(sim_time_s, 3),
            wall_time_s=wall_time_s,
            uavs=[u.result for u in self.uavs],
            landing_order=list(self.landing_order),
            min_separation_m=None if len(self.uavs) < 2 else self.min_separation_m,
        )
        out = result.to_json()
        p50s, p99s = [], []
        for uav, row in zip(self.uavs, out["uavs"], strict=True):
            stats: dict[str, Any] = {}
            if uav.stats_path is not None and uav.stats_path.exists():
                stats = json.loads(uav.stats_path.read_text())
            row["companion_exit_status"] = uav.process.returncode if uav.process else None
            row["setpoint_latency_p50_ms"] = stats.get("setpoint_latency_p50_ms")
            row["setpoint_latency_p99_ms"] = stats.get("setpoint_latency_p99_ms")
            row["setpoints_received"] = uav.vehicle.stats.setpoints
            if row["setpoint_latency_p50_ms"] is not None:
                p50s.append(row["setpoint_latency_p50_ms"])
                p99s.append(row["setpoint_latency_p99_ms"])
        out["setpoint_latency_p50_ms"] = max(p50s) if p50s else None
        out["setpoint_latency_p99_ms"] = max(p99s) if p99s else None
        out["rover_daemon_exit_status"] = self.daemon.returncode if self.daemon else None
        out["logs"] = str(self.workdir)
        self.result = result
        return out

    def cleanup(self, keep: bool) -> None:
        if self._own_workdir and not keep:
            shutil.rmtree(self.workdir, ignore_errors=True)


async def run_hil_async(
    scenario: Scenario,
    estimator: str | None = None,
    workdir: Path | None = None,
    log: HilLog | None = None,
    live: tuple[str, int] | None = None,
) -> tuple[RunResult, dict[str, Any]]:
    """Run with SIGINT/SIGTERM stopping the run cleanly; the work directory is kept on failure."""
    if log is not None:
        log.folder.mkdir(parents=True, exist_ok=True)
        before = set(log.folder.glob("uav*.mcap"))
    hil = HilRun(scenario, estimator, workdir, log, live)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stop.set)
    try:
        out = await hil.run(stop)
    finally:
        for signum in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(signum)
    hil.cleanup(keep=not hil.result.success)
    if hil.result.success and hil._own_workdir:
        out["logs"] = None
    if log is not None:
        out["flight_logs"] = sorted(str(p) for p in set(log.folder.glob("uav*.mcap")) - before)
        truth = hil.truth_path
        out["truth_log"] = str(truth) if truth is not None and truth.exists() else None
    return hil.result, out


def run_hil(
    scenario: Scenario,
    estimator: str | None = None,
    workdir: Path | None = None,
    log: HilLog | None = None,
    live: tuple[str, int] | None = None,
) -> tuple[RunResult, dict[str, Any]]:
    return asyncio.run(run_hil_async(scenario, estimator, workdir, log, live))
