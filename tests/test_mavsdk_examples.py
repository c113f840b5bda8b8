"""The stock MAVSDK-Python examples, unmodified, against ``emulator vehicle``'s emulated PX4s.

Each example (``tests/mavsdk_examples/``, copied verbatim, BSD-3) runs as its
own process through the gRPC ``mavsdk_grpc`` package and its bundled
``mavsdk_server`` — a MAVSDK core this project did not write — against its
own vehicle of one ``VehicleHost`` (what ``python -m emulator vehicle
--vehicles N`` runs), all side by side so the whole set takes as long as the
longest. Each must exit cleanly (or, for the ones that never end, print what
they stream) and the vehicle's true state must show it did what it says.
"""

from __future__ import annotations

import asyncio
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from emulator.loopback_ports import free_tcp_port, free_udp_port_range
from emulator.mavlink_frames import GeodeticOrigin
from emulator.vehicle_command import VehicleHost

pytest.importorskip("mavsdk_grpc", reason="the test extra installs mavsdk-grpc")
pytestmark = [pytest.mark.asyncio, pytest.mark.timeout(150)]
EXAMPLES = Path(__file__).resolve().parent / "mavsdk_examples"
RUNNER = EXAMPLES / "run_example.py"


@dataclass
class Run:
    name: str
    endless: bool = False
    """telemetry and goto never return: stopped once they showed what they do."""
    output: str = ""
    status: int | None = None
    trace: list[tuple[float, tuple[float, ...], float, str, bool]] = field(default_factory=list)

    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    elapsed_s: float = 0.0

    def positions(self) -> np.ndarray:
        """World positions relative to where the vehicle started (its PX4 local origin)."""
        return np.array([p for _, p, _, _, _ in self.trace]) - np.array(self.origin)


RUNS = [
    Run("offboard_attitude"),
    Run("offboard_velocity_ned"),
    Run("offboard_velocity_body"),
    Run("offboard_position_ned"),
    Run("takeoff_and_land"),
    Run("goto", endless=True),
    Run("all_params"),
    Run("telemetry", endless=True),
    Run("mission"),
]
GOTO_TARGET = GeodeticOrigin().world_from_geodetic(47.397606, 8.543060, 488.0 + 20.0)


def goto_arrived(run: Run) -> bool:
    return bool(run.trace) and math.dist(run.trace[-1][1], GOTO_TARGET) < 1.0


def telemetry_seen(run: Run) -> bool:
    return all(
        word in run.output
        for word in ("Battery:", "GPS info:", "In air:", "Position: [latitude_deg")
    )


async def run_example(run: Run, api_port: int, grpc_port: int, stop_when) -> None:
    process = await asyncio.create_subprocess_exec(
        sys.executable,
        str(RUNNER),
        str(EXAMPLES / f"{run.name}.py"),
        str(api_port),
        str(grpc_port),
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.STDOUT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    assert process.stdout is not None

    async def read() -> None:
        async for line in process.stdout:
            run.output += line.decode(errors="replace")

    reader = asyncio.create_task(read())
    started = asyncio.get_running_loop().time()
    try:
        async with asyncio.timeout(130):
            while process.returncode is None:
                if run.endless and stop_when(run):
                    process.terminate()
                await asyncio.wait({asyncio.ensure_future(process.wait())}, timeout=0.2)
    except TimeoutError:
        run.output += "\n[the test stopped it after 130 s]"
    finally:
        if process.returncode is None:
            process.kill()
        run.status = await process.wait()
        await reader
        run.elapsed_s = asyncio.get_running_loop().time() - started


async def sample(host: VehicleHost, stop: asyncio.Event) -> None:
    for run, v in zip(RUNS, host.vehicles, strict=True):
        run.origin = v.api.local_origin_m
    while not stop.is_set():
        for run, v in zip(RUNS, host.vehicles, strict=True):
            s = v.api.state
            run.trace.append(
                (
                    host.now_s(),
                    tuple(s.position_m.tolist()),
                    tuple(s.velocity_mps.tolist()),
                    v.api.mode.mavsdk_name,
                    v.api.armed,
                )
            )
        await asyncio.sleep(0.1)


async def test_the_stock_examples_run_unmodified_and_do_what_they_say():
    api = free_udp_port_range(len(RUNS))
    host = VehicleHost(None, api_port=api, gcs_port=0, vehicles=len(RUNS))
    await host.start()
    stop = asyncio.Event()
    world = asyncio.create_task(host.run(stop))
    sampler = asyncio.create_task(sample(host, stop))
    stops = {"goto": goto_arrived, "telemetry": telemetry_seen}
    try:
        await asyncio.gather(
            *(
                run_example(run, api + i, free_tcp_port(), stops.get(run.name, lambda r: False))
                for i, run in enumerate(RUNS)
            )
        )
    finally:
        stop.set()
        await asyncio.gather(world, sampler, return_exceptions=True)
        await host.stop()
    for run in RUNS:
        print(f"{run.name}: exit {run.status} after {run.elapsed_s:.1f} s")
    by_name = {r.name: r for r in RUNS}
    for run in RUNS:
        if not run.endless:
            assert run.status == 0, f"{run.name} exited {run.status}:\n{run.output[-3000:]}"
        assert "failed" not in run.output.lower().replace("failed_", ""), run.output[-2000:]

    att = by_name["offboard_attitude"]
    assert "-- Starting offboard" in att.output and "-- Stopping offboard" in att.output
    assert {"OFFBOARD"} <= {mode for *_, mode, _ in att.trace}

    ned = by_name["offboard_velocity_ned"].positions()
    assert ned[:, 2].max() > 6.0  # "Go up 2 m/s" for 4 s
    vel = by_name["offboard_velocity_ned"].trace
    assert max(v[1] for _, _, v, _, _ in vel) == pytest.approx(2.0, abs=0.3)  # north 2 m/s
    assert min(v[0] for _, _, v, _, _ in vel) == pytest.approx(-2.0, abs=0.3)  # west 2 m/s

    body = by_name["offboard_velocity_body"]
    assert "-- Turn clock-wise and climb" in body.output
    assert body.positions()[:, 2].max() > 1.0

    pos = by_name["offboard_position_ned"].positions()
    # NED (5, 10, -5): 5 m north, 10 m east, 5 m up.
    assert np.linalg.norm(pos - [10.0, 5.0, 5.0], axis=1).min() < 0.5

    tal = by_name["takeoff_and_land"].positions()
    assert tal[:, 2].max() == pytest.approx(2.5, abs=0.2)  # MIS_TAKEOFF_ALT

    assert goto_arrived(by_name["goto"])

    params = by_name["all_params"].output
    assert "COM_OF_LOSS_T: 1.0" in params and "MIS_TAKEOFF_ALT: 2.5" in params

    assert telemetry_seen(by_name["telemetry"])

    mission = by_name["mission"]
    assert "Mission progress: 3/3" in mission.output
    modes_seen = [mode for *_, mode, _ in mission.trace]
    assert "MISSION" in modes_seen and "RETURN_TO_LAUNCH" in modes_seen
    home = mission.positions()[-1]
    assert math.hypot(home[0], home[1]) < 1.0 and home[2] < 0.05  # landed back at home
