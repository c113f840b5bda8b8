"""The companion introduces itself to PX4 as its companion computer, not as a ground station.

MAVSDK's default identity is a ground station (system 245, component 190):
PX4 would then see a second GCS heartbeat on the companion's link, beside
QGroundControl's. As a companion computer (MAVSDK 4.1
``ComponentType.COMPANION_COMPUTER``) it is component 195 of the vehicle's
own system, with heartbeat type MAV_TYPE_ONBOARD_CONTROLLER. What the
companion sends is read on the wire: a UDP relay between the real MAVSDK and
the emulated PX4 decodes every packet from the companion with pymavlink.
"""

from __future__ import annotations

import asyncio
import contextlib
import select
import socket
import threading
from collections.abc import Iterator

import mavsdk
import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion.messages import AttitudeSetpoint
from companion.offboard.mavsdk_link import MavsdkVehicleLink
from emulator.loopback_ports import free_udp_port
from emulator.mavlink_vehicle import EmulatedPx4
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.scenario import VehicleSpec

pytestmark = [pytest.mark.asyncio, pytest.mark.timeout(60)]

MAV_COMP_ID_PATHPLANNER = 195  # the component id MAVSDK gives a companion computer


@pytest.fixture(scope="module", autouse=True)
def quiet_mavsdk_logs():
    mavsdk.log_subscribe(lambda level, message, file, line: True)


class WireTap:
    """Forwards UDP both ways between the vehicle and MAVSDK, decoding MAVSDK's side."""

    def __init__(self, vehicle_port: int, mavsdk_port: int) -> None:
        self._from_vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._from_vehicle.bind(("127.0.0.1", vehicle_port))
        self._to_mavsdk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._to_mavsdk.bind(("127.0.0.1", 0))
        self._mavsdk = ("127.0.0.1", mavsdk_port)
        self._vehicle: tuple[str, int] | None = None
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self.from_companion: list[mavlink.MAVLink_message] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._from_vehicle, self._to_mavsdk], [], [], 0.05)
            if self._from_vehicle in ready:
                data, self._vehicle = self._from_vehicle.recvfrom(65536)
                self._to_mavsdk.sendto(data, self._mavsdk)
            if self._to_mavsdk in ready:
                data, _ = self._to_mavsdk.recvfrom(65536)
                self.from_companion.extend(self._parser.parse_buffer(data) or [])
                if self._vehicle is not None:
                    self._from_vehicle.sendto(data, self._vehicle)

    @contextlib.contextmanager
    def running(self) -> Iterator[WireTap]:
        self._thread.start()
        try:
            yield self
        finally:
            self._stop.set()
            self._thread.join(2.0)
            self._from_vehicle.close()
            self._to_mavsdk.close()


@pytest.mark.parametrize("system_id", [1, 2])
async def test_companion_heartbeats_as_the_vehicles_companion_computer(system_id: int) -> None:
    vehicle_port, mavsdk_port = free_udp_port(), free_udp_port()
    airframe = PointMassQuadrotor(
        VehicleSpec(), QuadrotorState(np.array([0.0, 0.0, 10.0]), np.zeros(3), yaw_rad=0.0)
    )
    with WireTap(vehicle_port, mavsdk_port).running() as tap:
        async with EmulatedPx4(system_id, vehicle_port, airframe):
            link = MavsdkVehicleLink(
                f"udpin://127.0.0.1:{mavsdk_port}", expected_system_id=system_id
            )
            try:
                await link.connect(10.0)
                await link.wait_ready(10.0)
                # Commands still reach PX4 and their ACKs come back to this identity.
                setpoint = AttitudeSetpoint(0.0, 0.0, 0.0, 0.0, 0.0, 0.5)
                await link.start_offboard(setpoint)
                await asyncio.sleep(1.5)  # MAVSDK heartbeats at 1 Hz
                await link.hold()
            finally:
                await link.close()
    heartbeats = [m for m in tap.from_companion if m.get_type() == "HEARTBEAT"]
    assert heartbeats, "the companion sent no heartbeat"
    for beat in heartbeats:
        assert (beat.get_srcSystem(), beat.get_srcComponent()) == (
            system_id,
            MAV_COMP_ID_PATHPLANNER,
        )
        assert beat.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        assert beat.type != mavlink.MAV_TYPE_GCS
    commands = [m for m in tap.from_companion if m.get_type() == "COMMAND_LONG"]
    assert commands and all(m.get_srcSystem() == system_id for m in commands)
