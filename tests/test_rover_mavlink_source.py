"""The rover daemon reads its own motion from a MAVLink rover autopilot (e.g. PX4/ArduPilot Rover).

A pymavlink peer on loopback plays the rover's autopilot: ATTITUDE and
LOCAL_POSITION_NED in NED; the source must hand out world-frame (z up) pad
states — heading counter-clockwise from x, the pad offset turned with the
rover, acceleration from the velocity — and ignore other systems.
"""

import math
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink

from emulator.loopback_ports import free_udp_port
from rover_link.daemon_config import MavlinkSourceSettings
from rover_link.rover_sources import MavlinkRoverSource

pytestmark = pytest.mark.asyncio


def _free_port() -> int:
    return free_udp_port()


class _Autopilot:
    """Sends MAVLink from its own UDP socket to the daemon's port, as a rover's telemetry link."""

    def __init__(self, port: int, system_id: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = port
        self.mav = mavlink.MAVLink(self, srcSystem=system_id, srcComponent=1)

    def write(self, data: bytes) -> None:
        self.sock.sendto(data, ("127.0.0.1", self.port))

    def close(self) -> None:
        self.sock.close()


async def _next(source: MavlinkRoverSource):
    state = await source.next_state(2.0)
    assert state is not None, "no rover state within 2 s"
    return state


async def test_mavlink_rover_states_come_out_in_the_world_frame_with_the_pad_offset():
    port = _free_port()
    settings = MavlinkSourceSettings(
        url=f"udpin:127.0.0.1:{port}",
        baud=57600,
        system_id=3,
        pad_offset_m=(0.5, 0.0, 0.4),
        accel_tau_s=0.05,
    )
    clock = iter(range(10**6)).__next__
    source = await MavlinkRoverSource.open(settings, lambda: float(clock()))
    rover = _Autopilot(port, system_id=3)
    stranger = _Autopilot(port, system_id=9)
    try:
        # Facing east in NED (yaw +90°) = world heading 0 (along x); moving east at 2 m/s.
        rover.mav.attitude_send(1000, 0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0)
        stranger.mav.local_position_ned_send(1000, 99.0, 99.0, -9.0, 0.0, 0.0, 0.0)
        rover.mav.local_position_ned_send(1000, 10.0, 20.0, -1.0, 0.0, 2.0, 0.0)
        first = await _next(source)
        assert first.heading_rad == pytest.approx(0.0, abs=1e-6)
        # world x = east + offset along the heading, y = north, z = −down + pad height
        assert first.position_m == pytest.approx((20.5, 10.0, 1.4))
        assert first.velocity_mps == pytest.approx((2.0, 0.0, 0.0))
        # 0.1 s later, 1 m/s faster east: acceleration follows the velocity (low-passed).
        rover.mav.local_position_ned_send(1100, 10.0, 20.2, -1.0, 0.0, 3.0, 0.0)
        second = await _next(source)
        assert second.acceleration_mps2[0] > 5.0  # 10 m/s² raw, τ = 0.05 s filter
        assert second.acceleration_mps2[1] == pytest.approx(0.0, abs=1e-9)
        assert await source.next_state(0.2) is None  # the stranger's message was ignored
    finally:
        rover.close()
        stranger.close()
        await source.close()


async def test_no_state_before_the_heading_is_known():
    port = _free_port()
    settings = MavlinkSourceSettings(f"udpin:127.0.0.1:{port}", 57600, None, (0, 0, 0), 0.2)
    source = await MavlinkRoverSource.open(settings, lambda: 0.0)
    rover = _Autopilot(port, system_id=1)
    try:
        rover.mav.local_position_ned_send(1000, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0)
        assert await source.next_state(0.3) is None
        rover.mav.attitude_send(1000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # facing north
        rover.mav.local_position_ned_send(1050, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0)
        state = await _next(source)
        assert state.heading_rad == pytest.approx(math.pi / 2)
    finally:
        rover.close()
        await source.close()
