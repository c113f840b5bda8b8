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
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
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
from companion.messages import LandingFlag, RoverState, VehicleTelemetry
from companion.rover_client import RoverLinkState
from emulator.camera_renderer import CameraRenderer
from emulator.fast_uav import start_state
from emulator.faults.udp_relay import LinkRelay
from emulator.hil_camera import HilCamera
from emulator.hil_configs import (
    HOST,
    ROVER_STATE_RATE_HZ,
    HilKeys,
    HilLog,
    companion_tables,
    daemon_tables,
    toml_text,
)
from emulator.hil_rover_feed import RoverFeed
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
from emulator.referee import CompanionEnd, Referee
from emulator.result import RunResult
from emulator.rover_motion import RoverMotion
from emulator.scenario import Scenario, UavSpec
from emulator.touchdown import detect_contact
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
STOP_GRACE_S = 8.0
START_GRACE_S = 30.0
"""Real time allowed, on top of the scenario's max_time_s, for processes to start."""
RESTART_AFTER_S = 2.0
"""A killed process is started again this long after (systemd's RestartSec)."""
SETTLE_S = 3.0
"""Out of Offboard this long (and not being landed by PX4): nothing more will happen."""
GROUNDED_AFTER_S = 20.0
"""A vehicle the pilot could not engage within this long (real time) is grounded."""
LEFT_PAD_M = 0.3
FORGED_FLAGS = 10


class HilError(RuntimeError):
    """The hil run could not be set up (a process would not start, a port would not bind)."""


@dataclass
class HilUav:
    spec: UavSpec
    vehicle: EmulatedPx4
    process: asyncio.subprocess.Process | None = None
    config_path: Path | None = None
    on_pad: bool = False
    left_pad: bool = False
    previous_z_m: float = 0.0
    stats_path: Path | None = None
    contacts_seen: int = 0
    camera: HilCamera | None = None
    realism: UavRealism | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    pilot: Pilot | None = None
    out_of_offboard_since_s: float | None = None
    ever_offboard: bool = False
    restarting: bool = False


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
        self._processes: list[asyncio.subprocess.Process] = []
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

    def _score(self, uav: HilUav, t_s: float) -> None:
        state = uav.vehicle.state
        z = float(state.position_m[2])
        previous, uav.previous_z_m = uav.previous_z_m, z
        if uav.spec.id in self.referee.down:
            return
        if uav.on_pad:
            if z > self._rover.position_m[2] + LEFT_PAD_M:
                uav.on_pad, uav.left_pad = False, True  # took off again for its goal
            else:
                self.referee.resting(
                    uav.spec.id, state.position_m, self._rover, self.scenario.rover.pad_size_m
                )
            return
        if z > self._rover.position_m[2] and z > 0.0:
            return
        # The vehicle clamps its velocity to the surface on contact: score the one before.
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
            self.scenario.rover.body_size_m,
        )
        if contact is None:
            return
        flag = self._heard.flag(time.monotonic())
        self.referee.contact(
            uav.spec.id,
            contact,
            self._rover,
            autopilot_mode=uav.vehicle.mode.mavsdk_name,
            cleared_uav_id=None if flag is None else flag.cleared_uav_id,
            leaving=uav.left_pad,
        )
        if uav.spec.id not in self.referee.down:
            uav.on_pad = True
        result = self.referee.results[uav.spec.id]
        log.info(
            "uav %d: %s at t=%.2f s, error %.3f m",
            uav.spec.id,
            result.outcome,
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
                self._score(uav, t)
                self._follow(uav, t)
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

    def _follow(self, uav: HilUav, t_s: float) -> None:
        """The pilot acts; note when the vehicle left Offboard (the companion let go)."""
        vehicle = uav.vehicle
        if uav.pilot is not None and not uav.restarting:
            done = uav.pilot.act(t_s, vehicle.rc_mode_switch)
            if done is not None:
                log.info("UAV %d: %s", uav.spec.id, done)
        if vehicle.mode == modes.OFFBOARD:
            uav.ever_offboard = True
            uav.out_of_offboard_since_s = None
        elif uav.out_of_offboard_since_s is None:
            uav.out_of_offboard_since_s = t_s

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
        """Flags clearing the stolen UAV, sealed with nothing but that UAV's own key files.

        Signed as the rover with a signing key made from the UAV's secret, and
        sealed as the UAV itself: both must be refused by every companion (the
        rover's public key does not verify the first; the second is not the
        rover's to send).
        """
        forger = self.faults.uav[0] if self.faults.uav else max(u.spec.id for u in self.uavs)
        secret = bytes.fromhex(self.keys.uav_keys_hex[forger])
        rover_public = signing_key(bytes.fromhex(self.keys.rover_seed_hex)).public_key()
        peers = tuple((HOST, port) for port in self._companion_radio_ports)
        as_rover = LinkKeys(ROVER_ID, signing_key=signing_key(secret), uav_keys={forger: (secret,)})
        as_itself = LinkKeys(
            forger, rover_public_keys=(rover_public,), uav_keys={forger: (secret,)}
        )
        flag = self._heard.flag(time.monotonic())
        seq = 1 if flag is None else flag.seq + 1
        for keys in (as_rover, as_itself):
            link = await UdpRadioTransport.open(UdpSettings(bind=(HOST, 0), peers=peers, keys=keys))
            try:
                for k in range(FORGED_FLAGS):
                    forged = LandingFlag(
                        self.now_s(),
                        True,
                        forger,
                        (forger,),
                        seq=seq + k,
                        engaged_uav_ids=(forger,),
                    )
                    await link.send_all(self.codec.encode_flag(forged))
                    await asyncio.sleep(0.05)
            finally:
                await link.close()
        log.info("forged %d flags clearing UAV %d with its own keys", 2 * FORGED_FLAGS, forger)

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
        with contextlib.suppress(ProcessLookupError):
            process.kill()
        await process.wait()
        log.info("companion %d killed at t=%.2f s", uav.spec.id, self.now_s())
        await asyncio.sleep(RESTART_AFTER_S)
        uav.process = await self._start_companion(uav)
        uav.restarting = False
        if uav.pilot is not None and not uav.pilot.took_over:
            uav.pilot.wants_engage = True  # the operator engages the new service again

    async def _restart_daemon(self) -> None:
        assert self.daemon is not None and self._daemon_config is not None
        with contextlib.suppress(ProcessLookupError):
            self.daemon.kill()
        await self.daemon.wait()
        log.info("rover daemon killed at t=%.2f s", self.now_s())
        await asyncio.sleep(RESTART_AFTER_S)
        self.daemon = await self._spawn(
            "rover-daemon", "-m", "rover_link", "daemon", "--config", str(self._daemon_config)
        )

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

    def _settled(self, uav: HilUav, t_s: float) -> bool:
        """Nothing more will happen to this UAV's score (see the module docstring)."""
        if uav.spec.id in self.referee.down:
            return True
        if uav.restarting:
            return False
        if not uav.ever_offboard or (uav.pilot is not None and uav.pilot.wants_engage):
            return t_s > GROUNDED_AFTER_S and not uav.ever_offboard  # the pilot cannot engage
        vehicle = uav.vehicle
        if vehicle.mode == modes.OFFBOARD or uav.out_of_offboard_since_s is None:
            return False
        if vehicle.mode in (modes.AUTO_LAND, modes.AUTO_RTL) and not vehicle.landed:
            return False  # PX4 is landing it
        return t_s - uav.out_of_offboard_since_s >= SETTLE_S

    def _done(self, t_s: float) -> bool:
        return all(self._settled(u, t_s) for u in self.uavs)

    # ---------------------------------------------------------------- processes

    async def _spawn(self, name: str, *args: str) -> asyncio.subprocess.Process:
        log_file = (self.workdir / f"{name}.log").open("ab")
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

    async def _companions_connected(self) -> None:
        """Wait until every companion's MAVSDK has sent its PX4 a heartbeat.

        A scenario's times (a pilot who takes over at 9 s, a camera that freezes at
        5 s) mean "into the flight"; a loaded machine takes seconds to start a Python
        process with OpenCV and MAVSDK, and a world clock started at the launch spent
        them: the pilot then took over a vehicle that was never engaged. Meanwhile the
        emulated PX4s run (they hold where they start and stream, as PX4 does before
        anyone connects); the rover and the scenario's clock wait.
        """
        deadline = time.monotonic() + START_GRACE_S
        while not all(u.vehicle.stats.peer_heartbeats > 0 for u in self.uavs):
            for u in self.uavs:
                u.vehicle.advance_to(time.monotonic())
            for u in self.uavs:
                if u.process is not None and u.process.returncode is not None:
                    log = self.workdir / f"companion-{u.spec.id}.log"
                    tail = log.read_text(errors="replace").strip().splitlines()[-3:]
                    raise HilError(
                        f"companion {u.spec.id} exited ({u.process.returncode}) before it "
                        f"connected: {' | '.join(tail) or 'no output'}"
                    )
            if time.monotonic() > deadline:
                raise HilError(f"the companions did not connect within {START_GRACE_S:.0f} s")
            await asyncio.sleep(1.0 / PHYSICS_RATE_HZ)

    async def _start_companion(self, uav: HilUav) -> asyncio.subprocess.Process:
        assert uav.config_path is not None and uav.stats_path is not None
        return await self._spawn(
            f"companion-{uav.spec.id}",
            "-m",
            "companion",
            "run",
            "--config",
            str(uav.config_path),
            "--stats-json",
            str(uav.stats_path),
        )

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
                    )
                )
            )
            self.daemon = await self._spawn(
                "rover-daemon", "-m", "rover_link", "daemon", "--config", str(self._daemon_config)
            )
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
            await self._companions_connected()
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
            await self._stop_processes()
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

    def _companion_end(self, uav: HilUav, stats: dict[str, Any]) -> CompanionEnd:
        """How the companion says it ended (its last process's stats), for the referee."""
        engaged = uav.ever_offboard or bool(stats.get("engagements"))
        state = str(stats.get("engagement", "engaged" if engaged else "idle"))
        if uav.pilot is not None and uav.pilot.took_over:
            state = "handed_over"
        reason = str(stats.get("reason", ""))
        if stats.get("abort_reason"):
            reason = f"landing aborted: {reason}"
        if uav.restarting or uav.process is None or uav.process.returncode not in (0, None):
            reason = (
                reason or f"companion exited with status {uav.process and uav.process.returncode}"
            )
        return CompanionEnd(engaged, state, reason)

    def _result(self, sim_time_s: float, wall_time_s: float) -> dict[str, Any]:
        stats_of: dict[int, dict[str, Any]] = {}
        for uav in self.uavs:
            stats: dict[str, Any] = {}
            if uav.stats_path is not None and uav.stats_path.exists():
                with contextlib.suppress(ValueError, OSError):
                    stats = json.loads(uav.stats_path.read_text())
            stats_of[uav.spec.id] = stats
        ends = {u.spec.id: self._companion_end(u, stats_of[u.spec.id]) for u in self.uavs}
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
        p50s, p99s = [], []
        for uav, row in zip(self.uavs, out["uavs"], strict=True):
            stats = stats_of[uav.spec.id]
            row["companion_exit_status"] = uav.process.returncode if uav.process else None
            row["setpoint_latency_p50_ms"] = stats.get("setpoint_latency_p50_ms")
            row["setpoint_latency_p99_ms"] = stats.get("setpoint_latency_p99_ms")
            row["setpoints_received"] = uav.vehicle.stats.setpoints
            row["engagement"] = stats.get("engagement")
            refused = stats.get("link_refused") or {}
            row["link_frames_forged"] = sum(
                int(refused.get(k, 0)) for k in ("forged", "role", "unknown_sender")
            )
            row["link_frames_replayed"] = int(refused.get("replayed", 0)) + int(
                refused.get("stale", 0)
            )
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
