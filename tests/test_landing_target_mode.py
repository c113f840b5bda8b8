"""``companion run`` as a precision-landing sensor: it never flies, PX4 lands on its estimate.

End to end on loopback: the emulated PX4 (MAVLink) holds 4 m above a pad on
a rover driving at 1 m/s; the emulator renders a down-looking camera
(precision landing wants the pad below the vehicle, where the landing
camera's forward tilt cannot see) and serves it; the companion service with
``[mission] output = "landing_target"`` detects the pad, estimates it and
sends LANDING_TARGET through MAVSDK; a ground station asks PX4 for a
precision landing (NAV_LAND, param2 = 2: required), and PX4 lands on the
moving pad by itself.
"""

from __future__ import annotations

import asyncio
import socket
import time
from pathlib import Path

import mavsdk
import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from test_companion_service import KEY, ROVER_PUB, free_port

from companion.offboard.mavsdk_link import MavsdkVehicleLink
from companion.sensing.camera_source import open_camera
from companion.service.config import parse_service_config
from companion.service.flight_service import FlightService, service_clock
from emulator.camera_renderer import CameraRenderer
from emulator.camera_stream import CameraStreamServer
from emulator.pad_surface import pad_or_ground
from emulator.px4 import modes
from emulator.px4.mavlink_link import EmulatedPx4
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.scenario import (
    CameraSpec,
    DisturbanceSpec,
    RoverSpec,
    StraightPath,
    VehicleSpec,
)
from rover_link.messages import RoverState

PAD_TOP_M, PAD_SIZE_M, ROVER_MPS = 0.4, 1.0, 1.0
CAMERA = CameraSpec(width_px=640, height_px=480, hfov_deg=90.0, tilt_deg=90.0, rate_hz=30.0)


@pytest.fixture(scope="module", autouse=True)
def quiet_mavsdk_logs():
    mavsdk.log_subscribe(lambda level, message, file, line: True)


def config_data(port: int, camera_port: int) -> dict:
    return {
        "vehicle": {"connection_url": f"udpin://127.0.0.1:{port}", "system_id": 1},
        "mission": {
            "uav_id": 1,
            "estimator": "vision",
            "station_behind_m": 8.0,
            "station_left_m": 0.0,
            "station_height_m": 9.6,
            "output": "landing_target",
        },
        "vision": {"tilt_deg": CAMERA.tilt_deg, "pad_height_m": PAD_TOP_M},
        "camera": {"kind": "emulator-stream", "host": "127.0.0.1", "port": camera_port},
        "rover_link": {
            "transport": "udp",
            "bind": "127.0.0.1:0",
            "peers": ["127.0.0.1:9"],
            "key_hex": KEY,
            "rover_public_key_hex": ROVER_PUB,
        },
    }


def test_landing_target_needs_an_estimator_that_sees_the_pad():
    data = config_data(14540, 5600)
    data["mission"]["estimator"] = "truth"
    with pytest.raises(ValueError, match=r"mission\.output"):
        parse_service_config(data, "lt.toml", Path("."))


@pytest.mark.asyncio
@pytest.mark.timeout(90)
async def test_px4_precision_lands_on_the_moving_pad_from_the_companions_estimates():
    t0 = time.monotonic()

    def rover_at(now: float) -> RoverState:
        t = now - t0
        return RoverState(
            t, (ROVER_MPS * t, 0.0, PAD_TOP_M), (ROVER_MPS, 0.0, 0.0), (0, 0, 0), 0.0, 0.0
        )

    def surface(x_m: float, y_m: float, clock_s: float):
        return pad_or_ground(rover_at(clock_s), PAD_SIZE_M, x_m, y_m)

    port = free_port()
    airframe = PointMassQuadrotor(
        VehicleSpec(), QuadrotorState(np.array([0.0, 0.5, 4.0]), np.zeros(3), yaw_rad=0.0)
    )
    renderer = CameraRenderer(
        CAMERA,
        DisturbanceSpec(),
        RoverSpec(path=StraightPath(0.0), speed_mps=ROVER_MPS, pad_height_m=PAD_TOP_M),
        np.random.default_rng(0),
    )
    vehicle = EmulatedPx4(
        1,
        port,
        airframe,
        surface=surface,
        clock=time.monotonic,
        start_mode=modes.HOLD,
        surface_top_m=PAD_TOP_M + 0.01,
    )
    server = CameraStreamServer("127.0.0.1", 0)
    await vehicle.start()
    await server.start()
    stop = asyncio.Event()

    async def film() -> None:
        while True:
            s = vehicle.state
            now = time.monotonic()
            frame = renderer.render(
                now, s.position_m, s.roll_rad, s.pitch_rad, s.yaw_rad, rover_at(now)
            )
            if frame is not None:
                server.publish(frame)
            await asyncio.sleep(1.0 / CAMERA.rate_hz)

    filming = asyncio.create_task(film())
    config = parse_service_config(config_data(port, server.port), "lt.toml", Path("."))
    clock = service_clock()
    link = MavsdkVehicleLink(config.vehicle.connection_url, expected_system_id=1, clock=clock)
    assert config.camera is not None
    camera = open_camera(config.camera, clock=clock)
    await camera.open()
    service = FlightService(
        config, link, None, camera, clock=clock, frame_time_offset_s=clock.epoch_s
    )
    running = asyncio.create_task(service.run(stop))
    try:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 30.0
        while vehicle.stats.landing_targets < 15:
            assert loop.time() < deadline, "no LANDING_TARGET from the companion"
            assert not running.done()
            await asyncio.sleep(0.05)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
            encoder = mavlink.MAVLink(None, 255, 190)
            land = encoder.command_long_encode(
                1, 1, mavlink.MAV_CMD_NAV_LAND, 0, 0, 2, 0, 0, 0, 0, 0
            )
            gcs.sendto(land.pack(encoder), ("127.0.0.1", vehicle.local_port))
        deadline = loop.time() + 40.0
        while not vehicle.contacts:
            assert loop.time() < deadline, f"no touchdown (mode {vehicle.mode.name})"
            await asyncio.sleep(0.05)
        contact = vehicle.contacts[0]
    finally:
        stop.set()
        await asyncio.wait_for(running, 20.0)
        await link.close()
        await camera.close()
        filming.cancel()
        await asyncio.gather(filming, return_exceptions=True)
        await server.stop()
        await vehicle.stop()
    rover = rover_at(contact.t_s)
    dx = contact.position_m[0] - rover.position_m[0]
    dy = contact.position_m[1] - rover.position_m[1]
    assert abs(dx) < PAD_SIZE_M / 2 and abs(dy) < PAD_SIZE_M / 2, (dx, dy)
    assert contact.position_m[2] == PAD_TOP_M
    assert service.setpoints_sent == 0  # it never flew: PX4 landed by itself
    assert service.landing_targets_sent >= 15
    assert service.supervisor.engagements == 0
