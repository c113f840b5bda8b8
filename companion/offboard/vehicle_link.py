"""The vehicle link interface: what the companion service needs from an autopilot.

One small interface, backends chosen by config (STYLE: python-can's BusABC):
MAVSDK to a PX4 (real, or the emulator's MAVLink vehicle in hil). Every call
that waits on the vehicle takes a timeout and raises ``VehicleLinkError``
with a sentence a person can act on.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

from companion.messages import AttitudeSetpoint, AutopilotTime, VehicleTelemetry


class VehicleLinkError(RuntimeError):
    """The vehicle refused, did not answer, or is not in a state to fly."""


class VehicleLink(ABC):
    on_autopilot_time: Callable[[AutopilotTime], None] | None = None
    """Called with each reading of the autopilot's clocks the link hears (the flight log
    records them, so it lines up with the autopilot's own log); None: not wanted."""
    on_geodetic_origin: Callable[[float, float, float], None] | None = None
    """Called once with (latitude_deg, longitude_deg, altitude_amsl_m) of the world frame's
    origin (the autopilot's local origin) when the link learns it; None: not wanted."""

    @abstractmethod
    async def connect(self, timeout_s: float) -> None: ...

    @abstractmethod
    async def wait_ready(self, timeout_s: float) -> None:
        """Until telemetry flows and the autopilot reports itself healthy to arm."""

    @abstractmethod
    def latest_telemetry(self) -> VehicleTelemetry | None:
        """The newest telemetry (its ``t_s`` on the companion's clock), or None."""

    @abstractmethod
    async def arm(self) -> None: ...

    @abstractmethod
    async def takeoff(self, altitude_m: float, timeout_s: float) -> None:
        """Autopilot take-off to ``altitude_m`` above home; returns once there."""

    @abstractmethod
    async def start_offboard(self, initial: AttitudeSetpoint) -> None:
        """Prime a setpoint stream with ``initial``, then ask for Offboard."""

    @abstractmethod
    async def request_offboard(self) -> None:
        """Ask for Offboard now (the setpoint stream is already up)."""

    @abstractmethod
    async def send_setpoint(self, setpoint: AttitudeSetpoint) -> None:
        """Stream this setpoint (the link keeps re-sending it until the next one)."""

    @abstractmethod
    async def stop_setpoints(self) -> None:
        """Stop streaming at once, with no mode or arm command: the companion lets go."""

    @abstractmethod
    async def send_landing_target(self, fields: dict[str, Any]) -> None:
        """One MAVLink LANDING_TARGET (``companion.offboard.landing_target`` fills it)."""

    @abstractmethod
    async def hold(self) -> None:
        """Leave offboard into the autopilot's own position hold."""

    @abstractmethod
    async def land(self) -> None: ...

    @abstractmethod
    async def disarm(self) -> None: ...

    @abstractmethod
    async def close(self) -> None: ...
