"""PX4's mission protocol and Mission mode through the real MAVSDK 4: upload, download, fly, RTL.

The mission is MAVSDK's (its own MissionItem → MAVLink items, with a speed
item and an RTL item appended), uploaded over the real protocol and flown by
the emulated PX4's navigator in real time: a take-off from the ground to the
first waypoint's altitude, two waypoints, then Return.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
from mavsdk_peer import until, vehicle_and_mavsdk

from emulator.mavlink_frames import GeodeticOrigin
from emulator.px4 import modes

pytestmark = pytest.mark.timeout(60)
NAN = float("nan")


def waypoint(east_m: float, north_m: float, up_m: float, speed_mps: float) -> MissionItem:
    lat, lon, _ = GeodeticOrigin().geodetic_from_world((east_m, north_m, 0.0))
    return MissionItem(
        lat, lon, up_m, speed_mps, True, NAN, NAN, MissionItem.CameraAction.NONE,
        NAN, NAN, NAN, NAN, NAN, MissionItem.VehicleAction.NONE,
    )  # fmt: skip


@pytest.mark.asyncio
async def test_mavsdk_uploads_downloads_and_flies_a_mission_then_returns():
    async with vehicle_and_mavsdk() as (vehicle, system):
        mission, action = MissionAsync(system), ActionAsync(system)
        telemetry = TelemetryAsync(system)
        plan = MissionPlan([waypoint(0.0, 8.0, 4.0, 5.0), waypoint(6.0, 8.0, 4.0, 5.0)])
        await mission.set_return_to_launch_after_mission(True)
        await mission.upload_mission(plan)
        assert vehicle.mission_protocol.uploads == 1
        assert len(vehicle.autopilot.navigator.mission.items) >= 3  # + speed and RTL items
        downloaded = await mission.download_mission()
        assert [round(i.relative_altitude_m, 2) for i in downloaded.mission_items] == [4.0, 4.0]
        assert downloaded.mission_items[1].longitude_deg == pytest.approx(
            plan.mission_items[1].longitude_deg, abs=1e-7
        )

        await action.arm()
        progress = []

        async def watch():
            async for p in mission.subscribe_mission_progress():
                progress.append((p.current, p.total))

        watcher = asyncio.create_task(watch())
        try:
            await mission.start_mission()
            assert vehicle.mode == modes.AUTO_MISSION
            await until(lambda: vehicle.state.position_m[2] > 3.5, 6.0, "took off")
            assert math.hypot(*vehicle.state.position_m[:2]) < 0.3  # straight up first
            await until(lambda: vehicle.mode == modes.AUTO_RTL, 20.0, "mission flown")
            async with asyncio.timeout(3.0):  # the next HEARTBEAT carries it (1 Hz)
                while await telemetry.flight_mode() != FlightMode.RETURN_TO_LAUNCH:
                    await asyncio.sleep(0.1)
            assert (2, 2) in progress
            assert await mission.is_mission_finished()
            # Return climbs first (RTL_RETURN_ALT, lowered in the cone), then heads home.
            await until(lambda: vehicle.state.position_m[2] > 6.0, 6.0, "return climb")
            await until(lambda: np.hypot(*vehicle.state.position_m[:2]) < 2.0, 12.0, "home")
        finally:
            watcher.cancel()
            await asyncio.gather(watcher, return_exceptions=True)
