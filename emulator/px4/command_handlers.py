"""COMMAND_LONG / COMMAND_INT as PX4 answers them: each command → the autopilot → a MAV_RESULT.

One handler per MAV_CMD, each a few lines turning the command's params
(MAVLink units and frames) into a ``Px4Autopilot`` call; the link sends
the COMMAND_ACK with the result to whoever asked. A command PX4 would
not know here is UNSUPPORTED, as PX4 answers.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from emulator.px4 import modes
from emulator.px4.commander import MavResult

if TYPE_CHECKING:
    from emulator.px4.mavlink_link import EmulatedPx4

FORCE_MAGIC = 21196.0
"""param2 of MAV_CMD_COMPONENT_ARM_DISARM that overrides PX4's checks (arm) or in-air refusal."""

Params = tuple[float, ...]


class CommandHandlers:
    """The commands one vehicle answers; ``handle`` returns the MAV_RESULT to ACK."""

    def __init__(self, vehicle: EmulatedPx4) -> None:
        self.vehicle = vehicle
        self._frame: int | None = None
        self.handlers: dict[int, Callable[[Params], int]] = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            mavlink.MAV_CMD_NAV_LAND: self.land,
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: self.return_to_launch,
            mavlink.MAV_CMD_DO_SET_MODE: self.set_mode,
            mavlink.MAV_CMD_DO_REPOSITION: self.reposition,
            mavlink.MAV_CMD_MISSION_START: self.mission_start,
            mavlink.MAV_CMD_DO_FLIGHTTERMINATION: self.terminate,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self.set_message_interval,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self.get_message_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self.request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self.request_version,
        }

    def handle(self, command: int, params: Params, frame: int | None = None) -> int:
        """``frame``: COMMAND_INT's (x, y already in degrees for global frames), None for LONG."""
        handler = self.handlers.get(command)
        if handler is None:
            return MavResult.UNSUPPORTED
        self._frame = frame
        return handler(params)

    def arm_disarm(self, params: Params) -> int:
        arm, force = params[0], params[1] == FORCE_MAGIC
        ap = self.vehicle.autopilot
        if arm == 1.0:
            return ap.arm(force, t_s=self.vehicle.now())
        if arm == 0.0:
            return ap.disarm(force)
        return MavResult.DENIED

    def takeoff(self, params: Params) -> int:
        """param7: altitude AMSL (NaN: MIS_TAKEOFF_ALT above the ground)."""
        altitude_amsl = params[6]
        world_z = None
        if math.isfinite(altitude_amsl):
            world_z = altitude_amsl - self.vehicle.origin.altitude_amsl_m
        return self.vehicle.autopilot.takeoff(world_z_m=world_z)

    def reposition(self, params: Params) -> int:
        """DO_REPOSITION (MAVSDK goto_location): param4 yaw (rad, NaN keeps), 5/6 lat/lon, 7 alt.

        The altitude is AMSL, or above home for a COMMAND_INT in a relative frame.
        """
        v = self.vehicle
        lat, lon, alt = params[4], params[5], params[6]
        if not (math.isfinite(lat) and math.isfinite(lon)) or (lat == 0.0 and lon == 0.0):
            lat = lon = math.nan
        origin = v.origin
        relative = self._frame in (3, 6, 11)  # GLOBAL_RELATIVE_ALT(_INT), TERRAIN_ALT_INT
        amsl = origin.altitude_amsl_m + v.autopilot.home_m[2] + alt if relative else alt
        x, y, z = origin.world_from_geodetic(
            lat if lat == lat else origin.latitude_deg,
            lon if lon == lon else origin.longitude_deg,
            amsl if amsl == amsl else origin.altitude_amsl_m,
        )
        if lat != lat:
            x = y = math.nan
        if amsl != amsl:
            z = math.nan
        yaw_ned = params[3]
        yaw = math.pi / 2 - yaw_ned if math.isfinite(yaw_ned) else math.nan
        return v.autopilot.reposition(x, y, z, yaw)

    def mission_start(self, params: Params) -> int:
        """MISSION_START: Mission mode from item param1 (PX4 ignores the last-item param2)."""
        ap = self.vehicle.autopilot
        first = int(params[0]) if math.isfinite(params[0]) else 0
        if ap.navigator.mission.valid:
            ap.navigator.mission.set_current(first)
        return ap.set_mode(modes.AUTO_MISSION, t_s=self.vehicle.now())

    def terminate(self, params: Params) -> int:
        """DO_FLIGHTTERMINATION (MAVSDK action.terminate): motors off at once, in the air too."""
        if params[0] < 0.5:
            return MavResult.ACCEPTED
        return self.vehicle.autopilot.terminate()

    def land(self, params: Params) -> int:
        """NAV_LAND; param2 PRECISION_LAND_MODE (1 opportunistic, 2 required): on the target."""
        precision = int(params[1]) if math.isfinite(params[1]) else 0
        return self.vehicle.autopilot.land(precision)

    def return_to_launch(self, params: Params) -> int:
        return self.vehicle.autopilot.return_to_launch()

    def set_mode(self, params: Params) -> int:
        mode = modes.mode_from_set_mode(params[0], params[1], params[2])
        return self.vehicle.autopilot.set_mode(mode, t_s=self.vehicle.now())

    def set_message_interval(self, params: Params) -> int:
        v = self.vehicle
        accepted = v.streams.set_interval(int(params[0]), params[1], v.physics_time())
        return MavResult.ACCEPTED if accepted else MavResult.UNSUPPORTED

    def get_message_interval(self, params: Params) -> int:
        streams = self.vehicle.streams
        msg_id = int(params[0])
        if msg_id not in streams.default_interval_s:
            return MavResult.UNSUPPORTED
        interval = streams.interval_s[msg_id]
        streams.encoder.message_interval_send(msg_id, round(interval * 1e6) if interval > 0 else -1)
        self.vehicle.count_sent()
        return MavResult.ACCEPTED

    def request_message(self, params: Params) -> int:
        sender = self.vehicle.streams.senders.get(int(params[0]))
        if sender is None:
            return MavResult.UNSUPPORTED
        sender()
        return MavResult.ACCEPTED

    def request_version(self, params: Params) -> int:
        self.vehicle.streams.autopilot_version()
        return MavResult.ACCEPTED
