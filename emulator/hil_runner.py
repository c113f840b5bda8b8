"""hil mode: the real companion service and rover daemon fly emulated PX4s, in real time.

Nothing of the companion or the rover runs in this process. Here live only
what stands in for the physical world: the rover's motion, one
``EmulatedPx4`` per UAV (a MAVLink system on loopback UDP where MAVSDK
expects PX4), the pad as the surface those vehicles touch, the pilot at the
field, and the referee. Started as separate processes, exactly as on the
vehicles:

* ``rover_link`` daemon, hearing the rover's state from here over the
  sealed UDP radio (``udp-state`` source) and broadcasting flag, queue and
  rover state to the UAVs over the same radio (and to the referee's ear);
* one ``companion run`` per UAV, idle until engaged, flying its vehicle
  through MAVSDK 4.

The pilot (``Pilot``) does what an operator does: once a companion
streams, it flips that vehicle's RC switch to Offboard — the engage. Faults
(``[faults]``) are injected at the real boundaries: the vehicle's RC and
its MAVLink socket (pilot takeover, refusals, telemetry blackout), the
camera stream (freeze, stop), the radio (a relay that loses, delays or silences
datagrams: ``faults.udp_relay``) and the processes (companion and rover
daemon killed with SIGKILL and restarted); ``rover_unsafe`` stops the
rover's state feed to the daemon, which then says "unsafe". The field realism
profile (``[realism]``, SPEC §5.6) acts at the same boundaries as in fast
mode, from the same models (``UavRealism``): the emulated PX4 flies the
field airframe and streams its EKF2-like estimate over MAVLink, the camera
stream carries the field camera through its pipeline's latency
(``hil_camera``), the rover's feed is its own noisy navigation in its own
frame (``RoverBroadcast``), the radio relay adds the field's link loss and
latency, and each companion's config holds what an integrator would write
(its calibration, the camera's nominal latency, the rotor radius). Scoring is fast mode's
(``emulator.referee``) on the true state at every physics step, and each
companion's own account of how it ended (its ``--stats-json``). Every child
is stopped with SIGTERM (then SIGKILL after a grace period) on success,
failure or Ctrl-C, and every socket here is closed before returning.

This module is the run's orchestration; its parts, one job each:
``hil_uav`` (a UAV's per-step scoring and pilot), ``hil_camera`` (the camera
stream), ``hil_rover_feed`` (what the daemon hears of the rover),
``hil_processes`` (starting, restarting, stopping the children),
``hil_configs`` (their config files), ``hil_result`` (the result JSON's hil
keys), ``faults.udp_relay`` and ``faults.forged_flags`` (the radio's faults
and attacks).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import shutil
import signal
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from companion.flight_log import FlightRecorder
from companion.flight_log.live_view import LiveView
from companion.messages import RoverState, VehicleTelemetry
from companion.rover_client import RoverLinkState
from emulator.camera_renderer import CameraRenderer
from emulator.fast_uav import start_state
from emulator.faults.forged_flags import forge_as_rover
from emulator.faults.udp_relay import LinkRelay
from emulator.hil_camera import HilCamera
from emulator.hil_configs import (
    HOST,
    ROVER_STATE_RATE_HZ,
    HilKeys,
    HilLog,
    companion_tables,
    daemon_tables,
    route_table,
    toml_text,
)
from emulator.hil_processes import RESTART_AFTER_S, ChildProcesses, HilError
from emulator.hil_result import add_hil_keys, companion_end, read_stats, worst_latencies
from emulator.hil_rover_feed import RoverFeed
from emulator.hil_uav import HilUav
from emulator.loopback_ports import free_udp_port
from emulator.pad_surface import pad_or_ground
from emulator.pilot import Pilot
from emulator.px4 import modes
from emulator.px4.mavlink_link import EmulatedPx4
from emulator.px4.world import SurfaceSample
from emulator.realism.link import link_faults
from emulator.realism.rover_broadcast import RoverBroadcast
from emulator.realism.uav_realism import UavRealism
from emulator.recorded_run import EMULATOR_MAP_ORIGIN
from emulator.referee import Referee
from emulator.result import RunResult
from emulator.rover_motion import RoverMotion
from emulator.scenario import Scenario, UavSpec
from emulator.wind import WindField
from rover_link.codec import ROVER_SEQ_BITS, RoverLinkCodec, SequenceCounter
from rover_link.key_files import signing_key
from rover_link.link_security import ROVER_ID, LinkKeys
from rover_link.transports.udp_radio import UdpRadioTransport, UdpSettings

__all__ = [
    "HilError",
    "HilLog",
    "HilRun",
    "companion_tables",
    "daemon_tables",
    "run_hil",
    "toml_text",
]

log = logging.getLogger(__name__)

HIL_ESTIMATORS = ("truth", "cooperative", "vision")
CAMERA_ESTIMATORS = ("cooperative", "vision")
EAR_ID = 0xFD
"""The referee's ear on the rover link: listens to the rover's signed flags, never speaks."""
"""Radio sender id of the emulator's rover-state feed (the rover is 0, UAVs their ids)."""
PHYSICS_RATE_HZ = 200.0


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
        self.faults = scenario.faults
        # The radio relay's faults: the scenario's and the field profile's link, as fast mode's.
        self.link_faults = link_faults(scenario.faults, scenario.realism)
        self.rover_broadcast = RoverBroadcast(scenario.realism, scenario.seed)
        self.log = log
        self.live = live  # (host, port): the truth here, companion i on port + i
        self._truth: FlightRecorder | None = None
        self.truth_path: Path | None = None
        self.estimator = estimator or scenario.estimator
        if self.estimator not in HIL_ESTIMATORS:
            raise HilError(f"estimator {self.estimator!r} is not available in hil mode")
        self.rover_feed = RoverFeed(self.rover_broadcast, self.estimator, [])
        self.motion = RoverMotion(scenario.rover)
        self._own_workdir = workdir is None
        self.workdir = workdir or Path(tempfile.mkdtemp(prefix="coopland-hil-"))
        self.children = ChildProcesses(self.workdir)
        self.keys = HilKeys.generate([u.id for u in scenario.uavs])
        self.codec = RoverLinkCodec()
        self.rover_seq = SequenceCounter(ROVER_SEQ_BITS)
        self.uavs: list[HilUav] = []
        self.daemon: asyncio.subprocess.Process | None = None
        self._daemon_config: Path | None = None
        self.referee = Referee([u.id for u in scenario.uavs], scenario.rover.body_size_m)
        self._t0 = 0.0
        self._rover: RoverState = self.motion.state_at(0.0)
        self._state_link: UdpRadioTransport | None = None
        self._ear: UdpRadioTransport | None = None
        self._heard = RoverLinkState(0.5, self.codec)
        self._background: set[asyncio.Task[None]] = set()
        self._done_faults: set[str] = set()
        self._relays: list[LinkRelay] = []
        self._companion_radio_ports: list[int] = []

    # ---------------------------------------------------------------- the world

    def now_s(self) -> float:
        """Scenario time: seconds since the rover started moving."""
        return time.monotonic() - self._t0

    def _surface(self, x_m: float, y_m: float, t_s: float) -> SurfaceSample:
        """The pad (a square on the rover at pad height) or the ground around it."""
        return pad_or_ground(self._rover, self.scenario.rover.pad_size_m, x_m, y_m)

    def _make_vehicle(
        self, spec: UavSpec, port: int, seed: np.random.SeedSequence, realism: UavRealism
    ) -> EmulatedPx4:
        """The emulated PX4: the (field) airframe, flying on and streaming its estimate."""
        surface_top_m = self._rover.position_m[2] + 0.01
        airframe = realism.airframe(
            start_state(spec, self._rover),
            lambda x, y, t: self._surface(x, y, t).height_m,
            surface_top_m,
        )
        wind = WindField(self.scenario.disturbance, np.random.default_rng(seed))
        faults = self.faults if self.faults.applies_to(spec.id) else None
        return EmulatedPx4(
            spec.id,
            port,
            airframe,
            surface=self._surface,
            wind=wind.step,
            clock=time.monotonic,
            self_stepping=False,
            start_airborne=True,
            start_mode=modes.POSCTL,  # the pilot flew it to its station
            refuse_arming=faults is not None and faults.arming_refused,
            refuse_offboard=faults is not None and faults.offboard_refused,
            surface_top_m=surface_top_m,
            estimate=realism.estimate_fn(),
        )

    def _cleared_uav_id(self) -> int | None:
        """Whom the rover's broadcast clears now, as the referee's ear heard it."""
        flag = self._heard.flag(time.monotonic())
        return None if flag is None else flag.cleared_uav_id

    def _true_telemetry(self, t_s: float) -> dict[int, VehicleTelemetry]:
        """Each airframe as it really is, for the ground-truth log."""
        return {
            u.spec.id: u.vehicle.airframe.telemetry(
                t_s, armed=u.vehicle.armed, landed=u.vehicle.landed
            )
            for u in self.uavs
        }

    async def _world_loop(self, stop: asyncio.Event) -> None:
        """Rover motion, vehicle physics, pilot, faults, scoring at 200 Hz; rover state at 50 Hz."""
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
                uav.score(t, self._rover, self.scenario, self.referee, self._cleared_uav_id)
                uav.follow(t)
            self.referee.separation(
                t,
                {u.spec.id: u.vehicle.state.position_m for u in self.uavs},
            )
            self._inject(t)
            if tick % state_every == 0:
                if self._truth is not None:
                    self._truth.record_truth(t, rover=self._rover, uavs=self._true_telemetry(t))
                # rover_unsafe: the rover's own feed stops, and a daemon that cannot tell how
                # its rover moves declares landing unsafe (its real unsafe path).
                if not self.faults.rover_unsafe(t):
                    heard = self.rover_feed(self._rover)  # its own navigation and frame
                    frames = self.codec.encode_rover_state(heard, self.rover_seq.next())
                    with contextlib.suppress(Exception):
                        await self._state_link.send_all(frames)
            tick += 1
            if self._done(t) or t > self.scenario.max_time_s:
                return
            wake += period
            delay = wake - loop.time()
            if delay < -0.25:
                wake = loop.time()
            await asyncio.sleep(max(0.0, delay))

    def _due(self, name: str, at_s: float | None, t_s: float) -> bool:
        """A fault that fires once, at ``at_s``."""
        if at_s is None or t_s < at_s or name in self._done_faults:
            return False
        self._done_faults.add(name)
        return True

    def _inject(self, t_s: float) -> None:
        f = self.faults
        if self._due("telemetry_loss", f.telemetry_loss_at_s, t_s):
            lasting = math.inf if f.telemetry_loss_for_s is None else f.telemetry_loss_for_s
            for uav in self._faulted():
                uav.vehicle.telemetry_blackout_until(time.monotonic() + lasting)
        if self._due("companion_restart", f.companion_restart_at_s, t_s):
            for uav in self._faulted():
                self._spawn_later(self._restart_companion(uav))
        if self._due("rover_restart", f.rover_restart_at_s, t_s):
            self._spawn_later(self._restart_daemon())
        if self._due("replay_attack", f.replay_attack_at_s, t_s):
            for relay in self._relays:  # an attacker in range re-sends all it recorded
                relay.replay_all()
        if self._due("forge_as_rover", f.forge_as_rover_at_s, t_s):
            self._spawn_later(self._forge_as_rover())

    def _link_faulty(self) -> bool:
        """Link faults and the replay attack need the relay on the radio."""
        f = self.link_faults
        return (
            f.link_loss > 0.0
            or f.link_latency_s > 0.0
            or f.link_silent_at_s is not None
            or f.replay_attack_at_s is not None
        )

    async def _forge_as_rover(self) -> None:
        """Flags clearing the stolen UAV, sealed with nothing but its own key files."""
        forger = self.faults.uav[0] if self.faults.uav else max(u.spec.id for u in self.uavs)
        flag = self._heard.flag(time.monotonic())
        sent = await forge_as_rover(
            self.keys.uav_keys_hex[forger],
            self.keys.rover_seed_hex,
            forger,
            self._companion_radio_ports,
            self.codec,
            1 if flag is None else flag.seq + 1,
            self.now_s,
        )
        log.info("forged %d flags clearing UAV %d with its own keys", sent, forger)

    def _faulted(self) -> list[HilUav]:
        return [u for u in self.uavs if self.faults.applies_to(u.spec.id)]

    def _spawn_later(self, work: Any) -> None:
        task = asyncio.create_task(work)
        self._background.add(task)
        task.add_done_callback(self._background.discard)

    async def _restart_companion(self, uav: HilUav) -> None:
        """SIGKILL in flight, then systemd's restart: the new service starts idle."""
        process = uav.process
        assert process is not None and uav.config_path is not None
        uav.restarting = True
        await self.children.kill(process)
        log.info("companion %d killed at t=%.2f s", uav.spec.id, self.now_s())
        await asyncio.sleep(RESTART_AFTER_S)
        uav.process = await self._start_companion(uav)
        uav.restarting = False
        if uav.pilot is not None and not uav.pilot.took_over:
            uav.pilot.wants_engage = True  # the operator engages the new service again

    async def _restart_daemon(self) -> None:
        assert self.daemon is not None and self._daemon_config is not None
        await self.children.kill(self.daemon)
        log.info("rover daemon killed at t=%.2f s", self.now_s())
        await asyncio.sleep(RESTART_AFTER_S)
        self.daemon = await self.children.daemon(self._daemon_config)

    async def _ear_loop(self) -> None:
        """The referee listens to the rover's broadcast like a UAV: whom it cleared, when."""
        assert self._ear is not None
        while True:
            frame = await self._ear.recv(0.5)
            if frame is not None:
                now = time.monotonic()
                self._heard.on_frame(frame, now)
                flag = self._heard.flag(now)
                if flag is not None:
                    self.referee.flag(now - self._t0, flag.cleared_uav_id)

    def _done(self, t_s: float) -> bool:
        return all(u.settled(t_s, self.referee) for u in self.uavs)

    # ---------------------------------------------------------------- processes

    async def _start_companion(self, uav: HilUav) -> asyncio.subprocess.Process:
        assert uav.config_path is not None and uav.stats_path is not None
        return await self.children.companion(uav.spec.id, uav.config_path, uav.stats_path)

    # ---------------------------------------------------------------- the run

    async def run(self, stop: asyncio.Event | None = None) -> dict[str, Any]:
        stop = stop or asyncio.Event()
        wall_start = time.perf_counter()
        scenario = self.scenario
        self._t0 = time.monotonic()
        seeds = np.random.SeedSequence(scenario.seed).spawn(len(scenario.uavs))
        mav_ports = [free_udp_port() for _ in scenario.uavs]
        radio_ports = [free_udp_port() for _ in scenario.uavs]
        self._companion_radio_ports = radio_ports
        daemon_port, state_port, ear_port = free_udp_port(), free_udp_port(), free_udp_port()
        # With link faults, each companion's radio goes through a relay that can fail.
        to_uav_ports, to_rover_ports = list(radio_ports), [daemon_port] * len(radio_ports)
        if self._link_faulty():
            for i, (spec, radio_port) in enumerate(zip(scenario.uavs, radio_ports, strict=True)):
                relay = LinkRelay(
                    self.link_faults, self.now_s, (HOST, radio_port), (HOST, daemon_port), spec.id
                )
                to_uav_ports[i], to_rover_ports[i] = free_udp_port(), free_udp_port()
                await relay.start(to_uav_ports[i], to_rover_ports[i])
                self._relays.append(relay)
        world: asyncio.Task[None] | None = None
        loops: list[asyncio.Task[None]] = []
        feed_key = LinkKeys(
            ROVER_ID, signing_key=signing_key(bytes.fromhex(self.keys.feed_seed_hex))
        )
        rover_public = signing_key(bytes.fromhex(self.keys.rover_seed_hex)).public_key()
        # The referee's ear only listens (one-way): signature and replay window, no handshake.
        ear_keys = LinkKeys(EAR_ID, rover_public_keys=(rover_public,))
        try:
            self._state_link = await UdpRadioTransport.open(
                UdpSettings(
                    bind=(HOST, 0),
                    peers=((HOST, state_port),),
                    keys=feed_key,
                )
            )
            self._ear = await UdpRadioTransport.open(
                UdpSettings(bind=(HOST, ear_port), peers=(), keys=ear_keys, one_way=True)
            )
            self._daemon_config = self.workdir / "rover.toml"
            self._daemon_config.write_text(
                toml_text(
                    daemon_tables(
                        scenario,
                        state_port,
                        daemon_port,
                        [*to_uav_ports, ear_port],
                        self.keys,
                        state_file=self.workdir / "rover-state.json",
                        route=route_table(scenario, self.rover_broadcast),
                    )
                )
            )
            self.daemon = await self.children.daemon(self._daemon_config)
            for index, (spec, mav_port, radio_port, rover_port, seed) in enumerate(
                zip(scenario.uavs, mav_ports, radio_ports, to_rover_ports, seeds, strict=True)
            ):
                realism = UavRealism(scenario, index, self.motion)
                vehicle = self._make_vehicle(spec, mav_port, seed, realism)
                takeover = (
                    self.faults.pilot_takeover_at_s if self.faults.applies_to(spec.id) else None
                )
                uav = HilUav(spec, vehicle, pilot=Pilot(takeover), realism=realism)
                uav.previous_z_m = float(vehicle.state.position_m[2])
                self.uavs.append(uav)
                await vehicle.start()
                camera_port = None
                if self.estimator in CAMERA_ESTIMATORS:
                    renderer = CameraRenderer(
                        scenario.camera,
                        scenario.disturbance,
                        scenario.rover,
                        np.random.default_rng(seed.spawn(1)[0]),
                        field=realism.field_camera,
                    )
                    uav.camera = HilCamera(
                        renderer,
                        scenario.camera.rate_hz,
                        lambda i=spec.id: self.faults.camera(i, self.now_s()),
                        realism.delivery,
                    )
                    await uav.camera.start()
                    camera_port = uav.camera.port
                uav.config_path = self.workdir / f"companion-{spec.id}.toml"
                tables = companion_tables(
                    spec,
                    scenario,
                    self.estimator,
                    mav_port,
                    radio_port,
                    rover_port,
                    self.keys,
                    camera_port,
                    self.log,
                    self.live,
                    realism,
                )
                uav.config_path.write_text(toml_text(tables))
                uav.stats_path = self.workdir / f"companion-{spec.id}-stats.json"
                uav.process = await self._start_companion(uav)
            self.rover_feed = RoverFeed(
                self.rover_broadcast, self.estimator, [u.vehicle.autopilot for u in self.uavs]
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
            await self.children.wait_connected(
                [(u.spec.id, u.vehicle, u.process) for u in self.uavs]
            )
            self._t0 = time.monotonic()  # the rover starts once every companion is connected
            world = asyncio.create_task(self._world_loop(stop), name="hil-world")
            loops = [
                asyncio.create_task(
                    u.camera.run(lambda v=u.vehicle: v.state, lambda: self._rover),
                    name=f"hil-camera-{u.spec.id}",
                )
                for u in self.uavs
                if u.camera is not None
            ]
            loops.append(asyncio.create_task(self._ear_loop(), name="hil-referee-ear"))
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
            for task in [*loops, *self._background]:
                task.cancel()
            await asyncio.gather(*loops, *self._background, return_exceptions=True)
            await self.children.stop_all()
            for uav in self.uavs:
                await uav.vehicle.stop()
                if uav.camera is not None:
                    await uav.camera.stop()
            for link in (self._state_link, self._ear):
                if link is not None:
                    await link.close()
            for relay in self._relays:
                await relay.close()
            if self._truth is not None:
                self._truth.close()
        sim_time = self.now_s()
        return self._result(sim_time, time.perf_counter() - wall_start)

    def _result(self, sim_time_s: float, wall_time_s: float) -> dict[str, Any]:
        stats_of = {u.spec.id: read_stats(u.stats_path) for u in self.uavs}
        ends = {
            u.spec.id: companion_end(
                stats_of[u.spec.id],
                ever_offboard=u.ever_offboard,
                took_over=u.pilot is not None and u.pilot.took_over,
                restarting=u.restarting,
                process=u.process,
            )
            for u in self.uavs
        }
        result = RunResult(
            scenario=self.scenario.name,
            mode="hil",
            estimator=self.estimator,
            seed=self.scenario.seed,
            sim_time_s=round(sim_time_s, 3),
            wall_time_s=wall_time_s,
            uavs=self.referee.finish(ends, self.scenario.max_time_s),
            landing_order=list(self.referee.landing_order),
            min_separation_m=None if len(self.uavs) < 2 else self.referee.min_separation_m,
            faults=self.faults.injected(),
        )
        out = result.to_json()
        for uav, row in zip(self.uavs, out["uavs"], strict=True):
            exit_status = uav.process.returncode if uav.process else None
            add_hil_keys(row, stats_of[uav.spec.id], exit_status, uav.vehicle.stats.setpoints)
        out["setpoint_latency_p50_ms"], out["setpoint_latency_p99_ms"] = worst_latencies(
            out["uavs"]
        )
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
