"""PX4 precision landing on the emulated PX4: LANDING_TARGET in, touchdown on the moving pad out.

First in process (Px4Autopilot on a simulated clock, the target measured at
the camera rate), then end to end: the companion's LandingTargetSender
(``companion.offboard.landing_target``) sends the pad through MAVSDK 4's
MavlinkDirect to the MAVLink EmulatedPx4, which lands on the pad by itself.
"""

from __future__ import annotations

import asyncio
import math
import socket

import numpy as np
import pytest
from mavsdk_peer import until, vehicle_and_mavsdk
from pymavlink.dialects.v20 import common as mavlink

from companion.estimation.truth import relative_estimate
from companion.offboard.landing_target import LandingTargetSender, landing_target_fields
from emulator.pad_surface import pad_or_ground
from emulator.px4 import MavResult, Px4Autopilot, modes
from emulator.px4.precland import PrecLandState
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.scenario import VehicleSpec
from rover_link.messages import RoverState

PAD_TOP_M, PAD_SIZE_M, ROVER_MPS = 0.4, 1.0, 1.0
DT = 0.005


def rover_at(t_s: float) -> RoverState:
    return RoverState(
        t_s, (ROVER_MPS * t_s, 0.0, PAD_TOP_M), (ROVER_MPS, 0.0, 0.0), (0, 0, 0), 0.0, 0.0
    )


def pad(x_m: float, y_m: float, t_s: float):
    return pad_or_ground(rover_at(t_s), PAD_SIZE_M, x_m, y_m)


def above(x: float, z: float, clock_s: float = 0.0) -> PointMassQuadrotor:
    return PointMassQuadrotor(
        VehicleSpec(), QuadrotorState(np.array([x, 1.0, z]), np.zeros(3), yaw_rad=0.0)
    )


def fly(ap: Px4Autopilot, seconds: float, t0: float, target_hz: float | None) -> float:
    t, every = t0, round(1.0 / (target_hz * DT)) if target_hz else 0
    for i in range(round(seconds / DT)):
        if every and i % every == 0:
            r = rover_at(t)
            ap.landing_target(t, (r.position_m[0], r.position_m[1], PAD_TOP_M))
        t += DT
        ap.step(t, DT)
        if not ap.armed:
            break
    return t


def touchdown_on_pad(ap: Px4Autopilot) -> tuple[float, float, float]:
    contact = ap.contacts[0]
    rover = rover_at(contact.t_s)
    dx = contact.position_m[0] - rover.position_m[0]
    dy = contact.position_m[1] - rover.position_m[1]
    rel = math.dist(contact.velocity_mps, contact.surface_velocity_mps)
    return dx, dy, rel


def test_precision_land_follows_the_moving_pad_down_and_touches_it():
    ap = Px4Autopilot(
        1, above(-3.0, 5.0), surface=pad, surface_top_m=PAD_TOP_M, start_mode=modes.HOLD
    )
    t = fly(ap, 1.0, 0.0, 30.0)
    assert ap.land(precision=2) == MavResult.ACCEPTED and ap.mode == modes.AUTO_PRECLAND
    t = fly(ap, 3.0, t, 30.0)
    assert ap.navigator.precland.state is PrecLandState.DESCEND_ABOVE_TARGET
    t = fly(ap, 30.0, t, 30.0)
    assert not ap.armed and ap.contacts
    dx, dy, rel = touchdown_on_pad(ap)
    assert abs(dx) < PAD_SIZE_M / 2 and abs(dy) < PAD_SIZE_M / 2, (dx, dy)
    assert rel < 1.0
    assert ap.contacts[0].position_m[2] == PAD_TOP_M


def test_without_a_target_opportunistic_lands_where_it_is_and_required_searches_first():
    ap = Px4Autopilot(
        1, above(-3.0, 5.0), surface=pad, surface_top_m=PAD_TOP_M, start_mode=modes.HOLD
    )
    assert ap.land(precision=1) == MavResult.ACCEPTED
    fly(ap, 1.0, 0.0, None)
    assert ap.navigator.precland.state is PrecLandState.FALLBACK
    required = Px4Autopilot(2, above(-3.0, 5.0), surface=pad, start_mode=modes.HOLD)
    assert required.land(precision=2) == MavResult.ACCEPTED
    fly(required, 4.0, 0.0, None)
    assert required.navigator.precland.state is PrecLandState.SEARCH
    assert required.state.position_m[2] > 6.0  # climbing to PLD_SRCH_ALT


@pytest.mark.asyncio
@pytest.mark.timeout(60)
async def test_the_companions_landing_target_stream_lands_the_emulated_px4_on_the_moving_pad():
    loop = asyncio.get_running_loop()
    t0 = loop.time()

    def moving_pad(x_m: float, y_m: float, t_s: float):
        return pad_or_ground(rover_at(t_s - t0), PAD_SIZE_M, x_m, y_m)

    kwargs = dict(surface=moving_pad, surface_top_m=PAD_TOP_M)
    async with vehicle_and_mavsdk(**kwargs) as (vehicle, system):
        ap = vehicle.autopilot
        ap.airframe.state.position_m = np.array([-2.0, 1.0, 4.0])
        # Put it in the air, holding, as a pilot would have flown it there.
        ap.commander.armed = True
        ap.land_detector.landed = ap.in_contact = False
        ap.commander.flew_since_arming = True
        ap.commander.switch(modes.HOLD)
        sender = LandingTargetSender(system)

        async def stream():
            while True:
                now = loop.time()
                rover = rover_at(now - t0)
                truth = vehicle.autopilot.reported()
                estimate = relative_estimate(rover, truth)
                fields = landing_target_fields(estimate, truth, round(now * 1e6), PAD_SIZE_M)
                await sender.send(fields)
                await asyncio.sleep(1.0 / 30.0)

        streaming = asyncio.create_task(stream())
        try:
            await until(lambda: vehicle.stats.landing_targets > 10, 3.0, "LANDING_TARGET arrives")
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
                encoder = mavlink.MAVLink(None, 255, 190)
                land = encoder.command_long_encode(
                    1, 1, mavlink.MAV_CMD_NAV_LAND, 0, 0, 2, 0, 0, 0, 0, 0
                )
                gcs.sendto(land.pack(encoder), ("127.0.0.1", vehicle.local_port))
            await until(lambda: vehicle.mode == modes.AUTO_PRECLAND, 2.0, "Precision Land")
            await until(lambda: vehicle.contacts, 25.0, "touchdown")
        finally:
            streaming.cancel()
            await asyncio.gather(streaming, return_exceptions=True)
        contact = vehicle.contacts[0]
        rover = rover_at(contact.t_s - t0)
        dx = contact.position_m[0] - rover.position_m[0]
        dy = contact.position_m[1] - rover.position_m[1]
        assert abs(dx) < PAD_SIZE_M / 2 and abs(dy) < PAD_SIZE_M / 2, (dx, dy)
        assert contact.position_m[2] == PAD_TOP_M
        assert math.dist(contact.velocity_mps, contact.surface_velocity_mps) < 1.0
        assert sender.sent > 30
