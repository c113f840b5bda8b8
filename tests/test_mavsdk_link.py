"""MavsdkVehicleLink against the emulated PX4, over real loopback UDP with the real MAVSDK 4.

These prove the frame conversions at the MAVLink boundary end to end: the
emulator converts with its own code (emulator.mavlink_frames), so a sign
error in companion.offboard.ned_frames shows up here as a wrong position,
heading or tilt, not as two errors cancelling.
"""

from __future__ import annotations

import asyncio
import math

import mavsdk
import numpy as np
import pytest

from companion.messages import AttitudeSetpoint
from companion.offboard.mavsdk_link import MavsdkVehicleLink
from companion.offboard.vehicle_link import VehicleLinkError
from emulator.loopback_ports import free_udp_port
from emulator.mavlink_vehicle import EmulatedPx4
from emulator.px4_modes import HOLD, OFFBOARD
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.scenario import VehicleSpec

pytestmark = [pytest.mark.asyncio, pytest.mark.timeout(60)]

YAW = 0.3  # world yaw (from east, counter-clockwise)


@pytest.fixture(scope="module", autouse=True)
def quiet_mavsdk_logs():
    mavsdk.log_subscribe(lambda level, message, file, line: True)


def free_port() -> int:
    return free_udp_port()


def airborne_vehicle(port: int, **kwargs) -> EmulatedPx4:
    airframe = PointMassQuadrotor(
        VehicleSpec(), QuadrotorState(np.array([3.0, -2.0, 10.0]), np.zeros(3), yaw_rad=YAW)
    )
    return EmulatedPx4(1, port, airframe, **kwargs)


async def test_telemetry_is_in_the_world_frame_and_setpoints_reach_px4_in_flu():
    port = free_port()
    async with airborne_vehicle(port) as vehicle:
        link = MavsdkVehicleLink(f"udpin://127.0.0.1:{port}", expected_system_id=1)
        try:
            await link.connect(10.0)
            await link.wait_ready(10.0)
            t = link.latest_telemetry()
            assert t is not None and t.armed and not t.landed
            assert t.position_m == pytest.approx((3.0, -2.0, 10.0), abs=0.02)
            assert t.yaw_rad == pytest.approx(YAW, abs=1e-3)
            # Nose down 0.1 rad in FLU: PX4 must fly forward along the heading.
            sp = AttitudeSetpoint(0.0, 0.05, 0.1, YAW, 0.0, 0.5)
            await link.start_offboard(sp)
            assert vehicle.mode == OFFBOARD
            for _ in range(50):
                await link.send_setpoint(sp)
                await asyncio.sleep(0.02)
            received = vehicle.offboard_setpoint
            assert received is not None
            assert (received.roll_rad, received.pitch_rad, received.yaw_rad) == pytest.approx(
                (0.05, 0.1, YAW), abs=1e-4
            )
            v = link.latest_telemetry().velocity_mps
            heading = math.atan2(v[1], v[0])
            # roll > 0 (left side up) adds velocity to the right of the heading
            assert YAW - 0.6 < heading < YAW
            assert math.hypot(v[0], v[1]) > 0.3
            await link.hold()
            assert vehicle.mode == HOLD
        finally:
            await link.close()


async def test_a_refused_offboard_and_a_wrong_system_id_are_link_errors():
    port = free_port()
    async with airborne_vehicle(port, refuse_offboard=True):
        wrong = MavsdkVehicleLink(f"udpin://127.0.0.1:{port}", expected_system_id=7)
        try:
            with pytest.raises(VehicleLinkError, match="system id 1, expected 7"):
                await wrong.connect(10.0)
        finally:
            await wrong.close()
    port = free_port()
    async with airborne_vehicle(port, refuse_offboard=True) as vehicle:
        link = MavsdkVehicleLink(f"udpin://127.0.0.1:{port}")
        try:
            await link.connect(10.0)
            await link.wait_ready(10.0)
            with pytest.raises(VehicleLinkError, match="start offboard refused"):
                await link.start_offboard(AttitudeSetpoint(0.0, 0.0, 0.0, YAW, 0.0, 0.5))
            assert vehicle.mode == HOLD
        finally:
            await link.close()


async def test_no_autopilot_is_a_timeout_error_naming_the_url():
    port = free_port()
    link = MavsdkVehicleLink(f"udpin://127.0.0.1:{port}")
    try:
        with pytest.raises(VehicleLinkError, match=f"no autopilot heartbeat on .*{port}"):
            await link.connect(1.0)
    finally:
        await link.close()
