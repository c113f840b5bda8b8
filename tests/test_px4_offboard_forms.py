"""PX4's offboard forms, goto, parameters and flight termination through the real MAVSDK 4.

The vehicle is the MAVLink EmulatedPx4 on loopback UDP in real time; the
client is the project's MAVSDK native binding, using the same calls as the
stock MAVSDK-Python examples (velocity NED and body, position NED, goto,
parameters). Frames are checked against the true state in the world frame
(x east, y north, z up), so a NED/ENU mix-up cannot cancel out.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import (
    OffboardAsync,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
from mavsdk_peer import until, vehicle_and_mavsdk

from companion.messages import AttitudeSetpoint
from emulator.mavlink_frames import GeodeticOrigin
from emulator.px4 import MavResult, Px4Autopilot, modes
from emulator.px4.position_control import TrajectorySetpoint
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.scenario import VehicleSpec

pytestmark = pytest.mark.timeout(60)
NORTH = math.pi / 2


@pytest.mark.asyncio
async def test_velocity_ned_velocity_body_and_position_ned_fly_as_px4_does():
    async with vehicle_and_mavsdk() as (vehicle, system):
        action, offboard = ActionAsync(system), OffboardAsync(system)
        await action.arm()
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -2.0, 0.0))  # up 2 m/s
        await offboard.start()
        assert vehicle.mode == modes.OFFBOARD
        await asyncio.sleep(2.0)
        s = vehicle.state
        assert s.velocity_mps[2] == pytest.approx(2.0, abs=0.3)
        assert abs(s.velocity_mps[0]) < 0.2 and abs(s.velocity_mps[1]) < 0.2

        # North at 2 m/s, turning to face east (NED yaw 90° = world yaw 0).
        await offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 90.0))
        await asyncio.sleep(2.5)
        s = vehicle.state
        assert s.velocity_mps[1] == pytest.approx(2.0, abs=0.3)  # north
        assert abs(s.velocity_mps[0]) < 0.3 and abs(s.velocity_mps[2]) < 0.3
        assert abs(s.yaw_rad) < math.radians(5)  # facing east

        # Body frame, facing east: forward is east, right is south.
        await offboard.set_velocity_body(VelocityBodyYawspeed(1.5, 1.0, 0.0, 0.0))
        await asyncio.sleep(2.5)
        s = vehicle.state
        assert s.velocity_mps[0] == pytest.approx(1.5, abs=0.3)
        assert s.velocity_mps[1] == pytest.approx(-1.0, abs=0.3)

        # Position NED: back above the start at 5 m, facing north.
        await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -5.0, 0.0))
        await until(
            lambda: np.linalg.norm(vehicle.state.position_m - [0, 0, 5]) < 0.3, 12.0, "back"
        )
        assert abs(vehicle.state.yaw_rad - NORTH) < math.radians(5)
        await offboard.stop()
        assert vehicle.mode == modes.HOLD
    assert vehicle.stats.setpoints > 100 and vehicle.stats.setpoints_rejected == 0


@pytest.mark.asyncio
async def test_parameters_list_read_and_set_change_behaviour_and_goto_flies_there():
    async with vehicle_and_mavsdk() as (vehicle, system):
        param, action = ParamAsync(system), ActionAsync(system)
        telemetry = TelemetryAsync(system)
        everything = await param.get_all_params()
        floats = {p.name: p.value for p in everything.float_params}
        ints = {p.name: p.value for p in everything.int_params}
        assert floats["COM_OF_LOSS_T"] == pytest.approx(1.0)
        assert floats["MIS_TAKEOFF_ALT"] == pytest.approx(2.5)
        assert ints["COM_OBL_RC_ACT"] == 0  # Position (Hold without an RC), PX4's default
        assert len(floats) + len(ints) == len(list(vehicle.params.px4_values()))

        await param.set_param_float("MIS_TAKEOFF_ALT", 4.0)
        assert await param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(4.0)
        await param.set_param_int("COM_OBL_RC_ACT", 4)  # Land on offboard loss
        assert vehicle.params.offboard_loss_action == 4
        assert await action.get_takeoff_altitude() == pytest.approx(4.0)

        await action.arm()
        await action.takeoff()
        await until(lambda: vehicle.mode == modes.HOLD, 10.0, "take-off")
        await until(lambda: vehicle.state.position_m[2] > 3.8, 3.0, "MIS_TAKEOFF_ALT")

        # goto_location: 20 m north, 6 m above home, facing east (AMSL altitude, yaw in degrees).
        origin = GeodeticOrigin()
        lat, lon, _ = origin.geodetic_from_world((0.0, 20.0, 0.0))
        await action.goto_location(lat, lon, origin.altitude_amsl_m + 6.0, 90.0)
        await until(
            lambda: np.linalg.norm(vehicle.state.position_m - [0, 20, 6]) < 0.5, 15.0, "goto"
        )
        assert vehicle.mode == modes.HOLD
        assert abs(vehicle.state.yaw_rad) < math.radians(3)  # facing east
        assert await telemetry.flight_mode() == FlightMode.HOLD


@pytest.mark.asyncio
async def test_kill_cuts_the_motors_in_the_air():
    async with vehicle_and_mavsdk() as (vehicle, system):
        action = ActionAsync(system)
        await action.arm()
        await action.takeoff()
        await until(lambda: vehicle.state.position_m[2] > 1.5, 6.0, "airborne")
        await action.kill()
        assert not vehicle.armed
        await until(lambda: vehicle.contacts, 3.0, "fell")
        assert vehicle.contacts[-1].velocity_mps[2] < -3.0  # it fell, nothing flew it down


def test_velocity_setpoints_are_limited_by_mpc_xy_vel_max_and_z_limits():
    ap = Px4Autopilot(
        1, PointMassQuadrotor(VehicleSpec(), QuadrotorState(np.array([0, 0, 20.0]), np.zeros(3)))
    )
    hover = AttitudeSetpoint(0, 0, 0, 0, 0, VehicleSpec().hover_thrust)
    t = 0.0
    for _ in range(4):
        ap.offboard_attitude(t, hover)
        t += 0.05
        ap.step(t, 0.05)
    assert ap.set_mode(modes.OFFBOARD) == MavResult.ACCEPTED
    fastest = 0.0
    for i in range(int(10.0 / 0.005)):
        if i % 4 == 0:
            ap.offboard_trajectory(t, TrajectorySetpoint(vx_mps=20.0, vz_mps=-10.0, yaw_rad=0.0))
        t += 0.005
        ap.step(t, 0.005)
        fastest = max(fastest, float(ap.state.velocity_mps[0]))
    vx, _, vz = ap.state.velocity_mps.tolist()
    limit = ap.params.mpc_xy_vel_max_mps
    assert limit - 0.5 < vx and fastest < limit + 0.05  # drag is met by the integrator
    assert vz == pytest.approx(-ap.params.mpc_z_vel_max_dn_mps, abs=0.1)
