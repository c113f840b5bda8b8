"""hil's child processes: the rover daemon and one companion per UAV, run as on the vehicles.

Each is a separate ``python -m`` process with its own log file in the run's
work directory, started the way systemd starts the services and stopped
the way it stops them: SIGTERM, then SIGKILL after ``STOP_GRACE_S``. A
process killed by a fault (``companion_restart_at_s``, ``rover_restart_at_s``)
is SIGKILLed and started again ``RESTART_AFTER_S`` later (systemd's
``RestartSec``). ``wait_connected`` holds the scenario's clock until every
companion's MAVSDK has reached its PX4: a loaded machine takes seconds to
start a Python process with OpenCV and MAVSDK.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from emulator.px4.mavlink_link import EmulatedPx4

log = logging.getLogger("emulator.hil_runner")

STOP_GRACE_S = 8.0
START_GRACE_S = 30.0
"""Real time allowed, on top of the scenario's max_time_s, for processes to start."""
RESTART_AFTER_S = 2.0
"""A killed process is started again this long after (systemd's RestartSec)."""
Process = asyncio.subprocess.Process


class HilError(RuntimeError):
    """The hil run could not be set up (a process would not start, a port would not bind)."""


class ChildProcesses:
    """Every process this run started, for starting, restarting and stopping them."""

    def __init__(self, workdir: Path) -> None:
        self.workdir = workdir
        self.started: list[Process] = []

    async def spawn(self, name: str, *args: str) -> Process:
        """``python *args`` with stdout and stderr appended to ``workdir/name.log``."""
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
        self.started.append(process)
        return process

    async def companion(self, uav_id: int, config: Path, stats: Path) -> Process:
        return await self.spawn(
            f"companion-{uav_id}",
            *("-m", "companion", "run", "--config", str(config), "--stats-json", str(stats)),
        )

    async def daemon(self, config: Path) -> Process:
        return await self.spawn(
            "rover-daemon", "-m", "rover_link", "daemon", "--config", str(config)
        )

    @staticmethod
    async def kill(process: Process) -> None:
        """SIGKILL (a fault: no chance to clean up), then reap it."""
        with contextlib.suppress(ProcessLookupError):
            process.kill()
        await process.wait()

    async def wait_connected(
        self, companions: Sequence[tuple[int, EmulatedPx4, Process | None]]
    ) -> None:
        """Wait until every companion's MAVSDK has sent its PX4 a heartbeat.

        A scenario's times (a pilot who takes over at 9 s, a camera that freezes at
        5 s) mean "into the flight"; a world clock started at the launch spent the
        start-up: the pilot then took over a vehicle that was never engaged.
        Meanwhile the emulated PX4s run (they hold where they start and stream, as
        PX4 does before anyone connects); the rover and the scenario's clock wait.
        """
        deadline = time.monotonic() + START_GRACE_S
        while not all(vehicle.stats.peer_heartbeats > 0 for _, vehicle, _ in companions):
            for _, vehicle, _ in companions:
                vehicle.advance_to(time.monotonic())
            for uav_id, _, process in companions:
                if process is not None and process.returncode is not None:
                    path = self.workdir / f"companion-{uav_id}.log"
                    tail = path.read_text(errors="replace").strip().splitlines()[-3:]
                    raise HilError(
                        f"companion {uav_id} exited ({process.returncode}) before it "
                        f"connected: {' | '.join(tail) or 'no output'}"
                    )
            if time.monotonic() > deadline:
                raise HilError(f"the companions did not connect within {START_GRACE_S:.0f} s")
            await asyncio.sleep(0.005)

    async def stop_all(self) -> None:
        """SIGTERM to every live child, SIGKILL to those still running after the grace."""
        alive = [p for p in self.started if p.returncode is None]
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
