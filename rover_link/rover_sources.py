"""Where the daemon learns how the rover moves: its MAVLink autopilot, or the emulator.

* ``mavlink``: a rover autopilot (ArduPilot Rover, PX4 rover) over any
  pymavlink connection string. LOCAL_POSITION_NED gives position and
  velocity, ATTITUDE the yaw and yaw rate; both are NED, converted here (the
  MAVLink boundary, and the only place) into the world frame x east, y north,
  z up. Neither message carries acceleration, so it is the velocity
  differentiated on the autopilot's own sample times and low-passed over
  ``accel_tau_s`` (the landing policy thresholds it at ~0.5 m/s², far above the
  noise that leaves). The pad's offset from the autopilot's reference point is
  rotated by the heading and its velocity gets ω × r, so the state describes
  the pad, as RoverState promises.
* ``udp-state``: RoverState frames sealed like any radio packet, from the
  emulator in hil mode, assembled by the same codec the UAVs use.

MAVLink states are stamped on the daemon's clock at receipt (the autopilot's
boot clock is nobody else's); emulator states keep the emulator's timestamp,
which the landing policy only ever differences within that one stream.
"""

from __future__ import annotations

import abc
import asyncio
import logging
import math
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from rover_link.codec import FrameAssembler
from rover_link.daemon_config import MavlinkSourceSettings, RoverSettings
from rover_link.messages import RoverState
from rover_link.transports.udp_radio import UdpRadioTransport

log = logging.getLogger(__name__)

Clock = Callable[[], float]
QUEUE_STATES = 8


class RoverSource(abc.ABC):
    @abc.abstractmethod
    async def next_state(self, timeout_s: float) -> RoverState | None:
        """The next rover state, or ``None`` if none arrived within ``timeout_s``."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Release the source; safe to call twice."""


def _wrap_pi(angle_rad: float) -> float:
    return math.remainder(angle_rad, math.tau)


class MavlinkStateBuilder:
    """Pure: MAVLink messages in, RoverState out (NED → world z up, pad offset, acceleration)."""

    def __init__(self, settings: MavlinkSourceSettings) -> None:
        self.settings = settings
        self._yaw_ned: float | None = None
        self._yaw_rate_ned = 0.0
        self._last_velocity: tuple[float, tuple[float, float, float]] | None = None
        self._accel = (0.0, 0.0, 0.0)

    def on_attitude(self, yaw_rad: float, yawspeed_radps: float) -> None:
        self._yaw_ned, self._yaw_rate_ned = yaw_rad, yawspeed_radps

    def on_local_position(
        self,
        time_boot_ms: int,
        north_east_down_m: tuple[float, float, float],
        velocity_ned_mps: tuple[float, float, float],
        received_s: float,
    ) -> RoverState | None:
        """A state once the heading is known (ATTITUDE seen); ``None`` before."""
        n, e, d = north_east_down_m
        vn, ve, vd = velocity_ned_mps
        velocity = (ve, vn, -vd)
        self._update_accel(time_boot_ms / 1000.0, velocity)
        if self._yaw_ned is None:
            return None
        heading = _wrap_pi(math.pi / 2.0 - self._yaw_ned)
        yaw_rate = -self._yaw_rate_ned
        fwd, left, up = self.settings.pad_offset_m
        c, s = math.cos(heading), math.sin(heading)
        rx, ry = c * fwd - s * left, s * fwd + c * left
        return RoverState(
            t_s=received_s,
            position_m=(e + rx, n + ry, -d + up),
            velocity_mps=(velocity[0] - yaw_rate * ry, velocity[1] + yaw_rate * rx, velocity[2]),
            acceleration_mps2=self._accel,
            heading_rad=heading,
            yaw_rate_radps=yaw_rate,
        )

    def _update_accel(self, t_s: float, velocity: tuple[float, float, float]) -> None:
        last = self._last_velocity
        self._last_velocity = (t_s, velocity)
        if last is None or not 0.0 < t_s - last[0] < 1.0:
            return  # first sample, a repeat, or a gap/reboot: differentiating would spike
        dt = t_s - last[0]
        raw = tuple((v - v0) / dt for v, v0 in zip(velocity, last[1], strict=True))
        alpha = dt / (self.settings.accel_tau_s + dt)
        ax, ay, az = (a + alpha * (r - a) for a, r in zip(self._accel, raw, strict=True))
        self._accel = (ax, ay, az)


class MavlinkRoverSource(RoverSource):
    """Reads the autopilot without a thread: the loop watches the connection's descriptor."""

    def __init__(self, connection: Any, settings: MavlinkSourceSettings, clock: Clock) -> None:
        self._connection = connection
        self._builder = MavlinkStateBuilder(settings)
        self._system_id = settings.system_id
        self._clock = clock
        self._states: asyncio.Queue[RoverState] = asyncio.Queue(QUEUE_STATES)
        self._loop = asyncio.get_running_loop()
        self._fd: int = connection.fd
        self._loop.add_reader(self._fd, self._drain)
        self._closed = False

    @classmethod
    async def open(cls, settings: MavlinkSourceSettings, clock: Clock) -> MavlinkRoverSource:
        connection = mavutil.mavlink_connection(
            settings.url, baud=settings.baud, source_system=254, dialect="common"
        )
        if getattr(connection, "fd", None) is None:
            connection.close()
            raise ValueError(f"mavlink: {settings.url!r} has no pollable descriptor")
        return cls(connection, settings, clock)

    def _drain(self) -> None:
        while True:
            try:
                message = self._connection.recv_msg()
            except OSError as exc:
                log.warning("mavlink: receive failed: %s", exc)
                return
            if message is None:
                return
            self._on_message(message)

    def _on_message(self, message: Any) -> None:
        if self._system_id is not None and message.get_srcSystem() != self._system_id:
            return
        kind = message.get_type()
        if kind == "ATTITUDE":
            self._builder.on_attitude(message.yaw, message.yawspeed)
        elif kind == "LOCAL_POSITION_NED":
            state = self._builder.on_local_position(
                message.time_boot_ms,
                (message.x, message.y, message.z),
                (message.vx, message.vy, message.vz),
                self._clock(),
            )
            if state is None:
                return
            if self._states.full():
                self._states.get_nowait()
            self._states.put_nowait(state)

    async def next_state(self, timeout_s: float) -> RoverState | None:
        try:
            async with asyncio.timeout(timeout_s):  # not wait_for: see transports.base
                return await self._states.get()
        except TimeoutError:
            return None

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._loop.remove_reader(self._fd)
        self._connection.close()


class UdpStateSource(RoverSource):
    """RoverState frames from the emulator, through the UDP radio and the codec."""

    def __init__(self, transport: UdpRadioTransport, max_age_s: float, clock: Clock) -> None:
        self.transport = transport
        self._assembler = FrameAssembler(max_age_s)
        self._clock = clock

    async def next_state(self, timeout_s: float) -> RoverState | None:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while (remaining := deadline - loop.time()) > 0:
            frame = await self.transport.recv(remaining)
            if frame is None:
                return None
            message = self._assembler.feed(frame, self._clock())
            if isinstance(message, RoverState):
                return message
        return None

    async def close(self) -> None:
        await self.transport.close()


async def open_rover_source(settings: RoverSettings, clock: Clock = time.monotonic) -> RoverSource:
    if settings.mavlink is not None:
        return await MavlinkRoverSource.open(settings.mavlink, clock)
    if settings.udp_state is not None:
        transport = await UdpRadioTransport.open(settings.udp_state.link)
        return UdpStateSource(transport, settings.max_age_s, clock)
    raise ValueError(f"rover source {settings.source!r} is not configured")
