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
        self.handlers: dict[int, Callable[[Params], int]] = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            mavlink.MAV_CMD_NAV_LAND: self.land,
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: self.return_to_launch,
            mavlink.MAV_CMD_DO_SET_MODE: self.set_mode,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self.set_message_interval,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self.get_message_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self.request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self.request_version,
        }

    def handle(self, command: int, params: Params) -> int:
        handler = self.handlers.get(command)
        return handler(params) if handler else MavResult.UNSUPPORTED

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

    def land(self, params: Params) -> int:
        return self.vehicle.autopilot.land()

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
