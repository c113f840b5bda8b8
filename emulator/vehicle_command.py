"""``python -m emulator vehicle [SCENARIO.toml]``: emulated PX4s alone, where PX4 SITL would be.

For any MAVLink client — a user's MAVSDK script, QGroundControl, MAVProxy,
their own companion (SPEC §5.2). Like PX4 SITL, instance i (UAV i+1) has
two MAVLink links: the API link streams PX4's "onboard" profile to
127.0.0.1:14540+i (where MAVSDK listens with ``udpin://…:14540``), the
ground-station link the "normal" profile to 127.0.0.1:14550 (one port for
all vehicles, each from its own source port, as QGroundControl expects).
``--api-port`` / ``--gcs-port`` move the bases (``--gcs-port 0`` turns the
ground-station link off), so tests and several users on one machine can
run side by side.

With a scenario the rover drives its path, each UAV starts where the file
puts it (in the air, armed, in Position mode: the pilot flew it there)
and each has a camera stream served on loopback TCP for a companion
(``[camera] kind = "emulator-stream"``), rendered only while a client is
connected. Without one: one vehicle on the ground at the origin
(``--vehicles N``: N of them, 2 m apart along x). One ``ready`` line per
vehicle on stdout once it is up; runs until SIGINT/SIGTERM, then closes
every socket and exits 0.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import signal
import sys
import time
from dataclasses import dataclass

import numpy as np

from companion.flight_log import FlightRecorder
from companion.flight_log.live_view import LiveView, LiveViewError, parse_address
from emulator.camera_renderer import CameraRenderer
from emulator.camera_stream import CameraStreamServer
from emulator.pad_surface import pad_or_ground
from emulator.px4.mavlink_link import EmulatedPx4
from emulator.px4.modes import POSCTL
from emulator.px4.streams import GCS_STREAM_RATES_HZ
from emulator.px4.world import SurfaceSample, flat_ground
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.recorded_run import EMULATOR_MAP_ORIGIN
from emulator.rover_motion import RoverMotion
from emulator.scenario import Scenario, VehicleSpec
from emulator.scenario_loader import ScenarioError, load_scenario
from emulator.wind import WindField
from rover_link.messages import RoverState

DEFAULT_API_PORT = 14540
DEFAULT_GCS_PORT = 14550
PHYSICS_RATE_HZ = 200.0
LIVE_EVERY = 4  # physics ticks per live-view update: 50 Hz, as the hil truth log
GROUND_SPACING_M = 2.0
EXIT_OK, EXIT_BAD_INPUT = 0, 2


@dataclass
class HostedVehicle:
    uav_id: int
    api: EmulatedPx4
    gcs: EmulatedPx4 | None
    api_port: int
    renderer: CameraRenderer | None = None
    camera: CameraStreamServer | None = None


class VehicleHost:
    """The emulated PX4s of one ``emulator vehicle`` process and the world they fly in."""

    def __init__(
        self,
        scenario: Scenario | None,
        *,
        host: str = "127.0.0.1",
        api_port: int = DEFAULT_API_PORT,
        gcs_port: int = DEFAULT_GCS_PORT,
        camera_port: int = 0,
        vehicles: int = 1,
        live: FlightRecorder | None = None,
    ) -> None:
        self.scenario = scenario
        self.live = live  # the Foxglove live view of the truth (--live), fed at 50 Hz
        self.host = host
        self.api_port = api_port
        self.gcs_port = gcs_port
        self.camera_port = camera_port
        self.count = len(scenario.uavs) if scenario is not None else vehicles
        self.motion = RoverMotion(scenario.rover) if scenario is not None else None
        self.rover: RoverState | None = self.motion.state_at(0.0) if self.motion else None
        self.vehicles: list[HostedVehicle] = []
        self._t0 = time.monotonic()

    def now_s(self) -> float:
        """Scenario time: seconds since the vehicles came up."""
        return time.monotonic() - self._t0

    def _surface(self, x_m: float, y_m: float, t_s: float) -> SurfaceSample:
        assert self.rover is not None and self.scenario is not None
        return pad_or_ground(self.rover, self.scenario.rover.pad_size_m, x_m, y_m)

    def _make(self, index: int, seed: np.random.SeedSequence | None) -> HostedVehicle:
        scenario = self.scenario
        api_port = self.api_port + index
        if scenario is None:
            uav_id = index + 1
            state = QuadrotorState(
                np.array([GROUND_SPACING_M * index, 0.0, 0.0]), np.zeros(3), yaw_rad=math.pi / 2
            )
            airframe = PointMassQuadrotor(VehicleSpec(), state)
            # PX4's local frame starts where its estimator started: each vehicle's own spot.
            kwargs: dict = {
                "surface": flat_ground,
                "local_origin_m": (GROUND_SPACING_M * index, 0.0, 0.0),
            }
        else:
            from emulator.fast_runner import start_state

            assert self.rover is not None and seed is not None
            spec = scenario.uavs[index]
            uav_id = spec.id
            airframe = PointMassQuadrotor(
                scenario.vehicle, start_state(spec, self.rover), scenario.realism
            )
            wind = WindField(scenario.disturbance, np.random.default_rng(seed))
            kwargs = {
                "surface": self._surface,
                "surface_top_m": self.rover.position_m[2],
                "wind": wind.step,
                "start_mode": POSCTL,
            }
        api = EmulatedPx4(
            uav_id,
            api_port,
            airframe,
            host=self.host,
            clock=time.monotonic,
            self_stepping=False,
            **kwargs,
        )
        gcs = None
        if self.gcs_port:
            gcs = EmulatedPx4(
                uav_id,
                self.gcs_port,
                host=self.host,
                clock=time.monotonic,
                self_stepping=False,
                stream_rates_hz=GCS_STREAM_RATES_HZ,
                autopilot=api.autopilot,
            )
        hosted = HostedVehicle(uav_id, api, gcs, api_port)
        if scenario is not None and seed is not None:
            hosted.renderer = CameraRenderer(
                scenario.camera,
                scenario.disturbance,
                scenario.rover,
                np.random.default_rng(seed.spawn(1)[0]),
            )
            port = self.camera_port + index if self.camera_port else 0
            hosted.camera = CameraStreamServer(self.host, port)
        return hosted

    async def start(self) -> list[str]:
        """Bring every vehicle up; returns the ``ready`` lines."""
        seeds: list[np.random.SeedSequence | None] = [None] * self.count
        if self.scenario is not None:
            seeds = list(np.random.SeedSequence(self.scenario.seed).spawn(self.count))
        lines = []
        for index in range(self.count):
            v = self._make(index, seeds[index])
            self.vehicles.append(v)
            await v.api.start()
            if v.gcs is not None:
                await v.gcs.start()
            if v.camera is not None:
                await v.camera.start()
            line = f"ready uav={v.uav_id} system_id={v.uav_id} api={self.host}:{v.api_port}"
            if v.gcs is not None:
                line += f" gcs={self.host}:{self.gcs_port}"
            if v.camera is not None:
                line += f" camera={self.host}:{v.camera.port}"
            lines.append(line)
        self._t0 = time.monotonic()
        return lines

    async def run(self, stop: asyncio.Event) -> None:
        """The world at 200 Hz (rover, physics, telemetry) and the cameras, until ``stop``."""
        tasks = [asyncio.create_task(self._world(stop), name="vehicle-world")]
        tasks += [
            asyncio.create_task(self._camera(v, stop), name=f"vehicle-camera-{v.uav_id}")
            for v in self.vehicles
            if v.camera is not None
        ]
        try:
            await stop.wait()
        finally:
            for task in tasks:
                task.cancel()
            results = await asyncio.gather(*tasks, return_exceptions=True)
            for result in results:
                if isinstance(result, Exception):
                    raise result

    async def _world(self, stop: asyncio.Event) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / PHYSICS_RATE_HZ
        wake = loop.time()
        tick = 0
        while not stop.is_set():
            if self.motion is not None:
                self.rover = self.motion.state_at(self.now_s())
            now = time.monotonic()
            for v in self.vehicles:
                v.api.advance_to(now)
                if v.gcs is not None:
                    v.gcs.advance_to(now)
            if self.live is not None and tick % LIVE_EVERY == 0:
                t = self.now_s()
                truth = {
                    v.uav_id: v.api.airframe.telemetry(t, armed=v.api.armed, landed=v.api.landed)
                    for v in self.vehicles
                }
                self.live.record_truth(t, rover=self.rover, uavs=truth)
            tick += 1
            wake += period
            delay = wake - loop.time()
            if delay < -0.25:
                wake = loop.time()
            await asyncio.sleep(max(0.0, delay))

    async def _camera(self, v: HostedVehicle, stop: asyncio.Event) -> None:
        """Frames stamped with CLOCK_MONOTONIC capture times, as hil's, while a client listens."""
        assert v.renderer is not None and v.camera is not None and self.scenario is not None
        loop = asyncio.get_running_loop()
        period = 1.0 / self.scenario.camera.rate_hz
        wake = loop.time()
        while not stop.is_set():
            if v.camera.client_count and self.rover is not None:
                s = v.api.state
                frame = v.renderer.render(
                    time.monotonic(), s.position_m, s.roll_rad, s.pitch_rad, s.yaw_rad, self.rover
                )
                if frame is not None:
                    v.camera.publish(frame)
            wake += period
            delay = wake - loop.time()
            if delay < -period:
                wake = loop.time()
            await asyncio.sleep(max(0.0, delay))

    async def stop(self) -> None:
        for v in self.vehicles:
            await v.api.stop()
            if v.gcs is not None:
                await v.gcs.stop()
            if v.camera is not None:
                await v.camera.stop()


_DESCRIPTION = """\
Emulated PX4s alone, where PX4 SITL would be, for any MAVLink client (a
MAVSDK script, QGroundControl, MAVProxy, a companion). Like SITL, instance i
(UAV i+1) streams its API link to 127.0.0.1:14540+i (MAVSDK listens with
udpin://127.0.0.1:14540) and its ground-station link to 127.0.0.1:14550;
--api-port and --gcs-port move the bases (--gcs-port 0: no ground-station
link).

With a scenario the rover drives its path, each UAV starts where the file
puts it (in the air, armed, in Position mode) with a camera stream on
loopback TCP for a companion (kind = "emulator-stream"). Without one: one
vehicle on the ground at the origin (--vehicles N: N of them, 2 m apart).
Prints one "ready" line per vehicle, runs until SIGINT or SIGTERM.

exit status: 0 stopped by a signal, 2 bad input (scenario or options)
"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "vehicle",
        help="emulated PX4s only, on PX4 SITL's ports, for any MAVLink client",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", nargs="?", help="scenario TOML; none: one on the ground")
    p.add_argument("--api-port", type=int, default=DEFAULT_API_PORT, help="API base port (14540)")
    p.add_argument(
        "--gcs-port", type=int, default=DEFAULT_GCS_PORT, help="ground station port (14550; 0: off)"
    )
    p.add_argument(
        "--camera-port", type=int, default=0, help="camera stream base port (0: any free one)"
    )
    p.add_argument(
        "--vehicles", type=int, default=1, help="without a scenario: this many, on the ground"
    )
    p.add_argument(
        "--live",
        metavar="[HOST:]PORT",
        help="serve the rover and the vehicles live to Foxglove (WebSocket, host 127.0.0.1)",
    )


async def _serve(host: VehicleHost) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stop.set)
    try:
        for line in await host.start():
            print(line, flush=True)
        await host.run(stop)
    finally:
        with contextlib.suppress(Exception):
            await host.stop()
        for signum in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(signum)


def main(args: argparse.Namespace) -> int:
    scenario = None
    if args.scenario:
        try:
            scenario = load_scenario(args.scenario)
        except ScenarioError as exc:
            print(f"emulator: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
    for name in ("api_port", "gcs_port", "camera_port"):
        port = getattr(args, name)
        if not 0 <= port <= 65535 or (name == "api_port" and port == 0):
            flag = "--" + name.replace("_", "-")
            print(f"emulator: {flag}: expected a port 1..65535, got {port}", file=sys.stderr)
            return EXIT_BAD_INPUT
    if args.vehicles < 1 or args.api_port + args.vehicles - 1 > 65535:
        print(f"emulator: --vehicles: expected 1 or more, got {args.vehicles}", file=sys.stderr)
        return EXIT_BAD_INPUT
    live = None
    if args.live:
        try:
            view = LiveView(*parse_address(args.live), name="coopland vehicle")
        except (ValueError, LiveViewError) as exc:
            print(f"emulator: --live: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        live = FlightRecorder(
            None,
            clock_description="vehicle: s since the vehicles came up",
            live=view,
            geodetic_origin=EMULATOR_MAP_ORIGIN,
        )
        print(f"live view: {view.url}", flush=True)
    host = VehicleHost(
        scenario,
        api_port=args.api_port,
        gcs_port=args.gcs_port,
        camera_port=args.camera_port,
        vehicles=args.vehicles,
        live=live,
    )
    try:
        asyncio.run(_serve(host))
    except OSError as exc:
        print(f"emulator: vehicle: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        if live is not None:
            live.close()
    return EXIT_OK
