"""A test helper, not a test: an emulated PX4 on loopback UDP with the real MAVSDK 4 on it.

pytest puts this folder on sys.path, so test files import it by name.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import AsyncIterator, Callable

import mavsdk
import numpy as np
import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

from emulator.loopback_ports import free_udp_port
from emulator.px4.mavlink_link import EmulatedPx4
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.scenario import VehicleSpec

NORTH = math.pi / 2


def on_the_ground() -> PointMassQuadrotor:
    return PointMassQuadrotor(
        VehicleSpec(), QuadrotorState(np.zeros(3), np.zeros(3), yaw_rad=NORTH)
    )


@contextlib.asynccontextmanager
async def vehicle_and_mavsdk(**kwargs: object) -> AsyncIterator[tuple[EmulatedPx4, object]]:
    """A self-stepping vehicle on the ground facing north, and MAVSDK's system for it."""
    mavsdk.log_subscribe(lambda level, message, file, line: level < mavsdk.LogLevel.WARN)
    port = free_udp_port()
    vehicle = EmulatedPx4(1, port, on_the_ground(), **kwargs)
    drone = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    async with vehicle:
        try:
            await drone.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await drone.first_autopilot(timeout_s=5.0)
            assert system is not None
            yield vehicle, system
        finally:
            drone.destroy()
            mavsdk.log_unsubscribe()
    assert vehicle.stats.handler_errors == 0


async def until(condition: Callable[[], object], timeout_s: float, what: str) -> None:
    """Wait (polling every 20 ms) for ``condition``; fails naming ``what`` on timeout."""
    try:
        async with asyncio.timeout(timeout_s):
            while not condition():
                await asyncio.sleep(0.02)
    except TimeoutError:
        pytest.fail(f"not within {timeout_s:g} s: {what}")
