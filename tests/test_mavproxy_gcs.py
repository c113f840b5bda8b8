"""MAVProxy as the ground station on the emulated PX4: connects, shows the mode, arms, switches.

MAVProxy 1.8.75 runs as its own process on the ground-station link (where
PX4 SITL streams to 14550; here a free port), driven through its command
line as a user types: it must detect the vehicle, read its parameters, show
PX4's mode in its prompt, arm, and switch modes. MAVProxy's ``mode NAME``
command cannot send PX4 modes in this version (it hands pymavlink a tuple
where a number goes: "required argument is not a float"), so the modes are
switched with its ``long DO_SET_MODE`` — the same COMMAND_LONG QGroundControl
sends. MAVProxy is installed without its GUI dependencies (``--no-deps``:
it wants opencv-python, which would replace the headless OpenCV here).
"""

from __future__ import annotations

import asyncio
import os
import sys

import pytest

from emulator.loopback_ports import free_udp_port
from emulator.px4 import modes
from emulator.vehicle_command import VehicleHost

pytestmark = [pytest.mark.asyncio, pytest.mark.timeout(90)]

try:
    import MAVProxy  # noqa: F401
except ImportError:
    if os.environ.get("CI"):
        raise
    pytest.skip(
        "MAVProxy is not installed (CI installs it with --no-deps)", allow_module_level=True
    )


async def test_mavproxy_connects_shows_the_mode_arms_and_switches_modes(tmp_path):
    gcs = free_udp_port()
    host = VehicleHost(None, api_port=free_udp_port(), gcs_port=gcs)
    await host.start()
    stop = asyncio.Event()
    world = asyncio.create_task(host.run(stop))
    vehicle = host.vehicles[0].api
    process = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "MAVProxy.mavproxy",
        f"--master=udpin:127.0.0.1:{gcs}",
        "--default-modules=link,arm,mode,cmdlong,param",
        f"--state-basedir={tmp_path}",
        stdin=asyncio.subprocess.PIPE,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.STDOUT,
        cwd=tmp_path,
    )
    assert process.stdin is not None and process.stdout is not None
    output = ""

    async def read() -> None:
        nonlocal output
        async for line in process.stdout:
            output += line.decode(errors="replace")

    async def until(text: str, timeout_s: float = 15.0, after: int = 0) -> int:
        """Wait for ``text`` printed after position ``after``; returns where it ends."""
        try:
            async with asyncio.timeout(timeout_s):
                while (at := output.find(text, after)) < 0:
                    await asyncio.sleep(0.1)
                return at + len(text)
        except TimeoutError:
            pytest.fail(f"MAVProxy never printed {text!r}:\n{output[-2000:]}")

    def type_in(command: str) -> None:
        process.stdin.write(f"{command}\n".encode())

    reader = asyncio.create_task(read())
    try:
        await until("Detected vehicle 1:1")
        await until("LOITER>")  # PX4's Hold, as MAVProxy names it
        await until("Received ")  # the parameter list, through PARAM_REQUEST_LIST
        type_in("arm throttle")
        await until("ARMED")
        assert vehicle.armed
        type_in("long DO_SET_MODE 1 4 2")  # AUTO.TAKEOFF
        taking_off = await until("TAKEOFF>")
        await until("LOITER>", 20.0, after=taking_off)  # take-off done: Hold
        assert vehicle.state.position_m[2] > 1.5
        type_in("long DO_SET_MODE 1 4 6")  # AUTO.LAND
        await until("LAND>")
        assert vehicle.mode == modes.AUTO_LAND
        type_in("exit")
    finally:
        if process.returncode is None:
            process.kill()  # it keeps its threads through SIGTERM
        await process.wait()
        reader.cancel()
        stop.set()
        await asyncio.gather(world, reader, return_exceptions=True)
        await host.stop()
