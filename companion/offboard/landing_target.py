"""coopland as a precision-landing sensor: the estimated pad sent as MAVLink LANDING_TARGET.

Instead of flying, the companion can hand its estimate of the pad to a stock
autopilot that lands by itself: PX4's precision landing (precland, with the
landing-target or vision-target estimator) or ArduPilot's PLND. One
LANDING_TARGET per camera frame, MAVLink's fields filled for both:

* ``position_valid = 1`` and x, y, z the pad in the autopilot's local NED
  frame (``frame = MAV_FRAME_LOCAL_NED``): what PX4's receiver turns into
  ``landing_target_pose`` (absolute and relative to the vehicle);
* ``angle_x`` / ``angle_y`` (the pad's direction from the vehicle, about its
  forward and right axes, as seen looking down), ``distance`` and ``size_x`` /
  ``size_y`` (the pad's angular size): what ArduPilot's PLND reads from a
  companion (PLND_TYPE = 1) and IR-LOCK-style consumers use.

LANDING_TARGET has no velocity field; the autopilot's estimator derives the
pad's motion from the positions (PX4: LTEST_MODE = 1, moving target).
Sent through MAVSDK 4's MavlinkDirect plugin, the native binding's way to
send any message. The pure part (``landing_target_fields``) imports no I/O.
"""

from __future__ import annotations

import json
import math
from typing import Any

from companion.messages import TargetEstimate, VehicleTelemetry
from companion.offboard.ned_frames import ned_from_enu

MAV_FRAME_LOCAL_NED = 1
LANDING_TARGET_TYPE_VISION_OTHER = 3


def landing_target_fields(
    estimate: TargetEstimate,
    telemetry: VehicleTelemetry,
    time_usec: int,
    pad_size_m: float = 1.0,
    home_height_m: float = 0.0,
) -> dict[str, Any]:
    """LANDING_TARGET's fields for the pad ``estimate`` puts relative to ``telemetry``'s vehicle.

    The vehicle's world position is what the autopilot reported (its local
    NED frame shifted up by ``home_height_m``, as the MAVSDK link builds it),
    so the pad goes back into that same local frame.
    """
    px, py, pz = telemetry.position_m
    rx, ry, rz = estimate.rel_position_m
    north, east, down = ned_from_enu(px + rx, py + ry, pz + rz - home_height_m)
    # Body-frame direction (forward, right, down) of the pad, heading only: a down-looking
    # sensor levelled by the autopilot's attitude, as IR-LOCK's angles are.
    c, s = math.cos(telemetry.yaw_rad), math.sin(telemetry.yaw_rad)
    forward, left = c * rx + s * ry, -s * rx + c * ry
    below = max(-rz, 1e-3)
    distance = math.sqrt(rx * rx + ry * ry + rz * rz)
    size = 2.0 * math.atan2(pad_size_m / 2.0, max(distance, 1e-3))
    return {
        "time_usec": time_usec,
        "target_num": 0,
        "frame": MAV_FRAME_LOCAL_NED,
        "angle_x": math.atan2(-left, below),
        "angle_y": math.atan2(forward, below),
        "distance": distance,
        "size_x": size,
        "size_y": size,
        "x": north,
        "y": east,
        "z": down,
        "q": [1.0, 0.0, 0.0, 0.0],
        "type": LANDING_TARGET_TYPE_VISION_OTHER,
        "position_valid": 1,
    }


class LandingTargetSender:
    """Sends LANDING_TARGET through MAVSDK's MavlinkDirect plugin of a connected system."""

    def __init__(self, system: Any, own_system_id: int = 245, own_component_id: int = 190) -> None:
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync

        self._direct = MavlinkDirectAsync(system)
        self._ids = (own_system_id, own_component_id)
        self.sent = 0

    async def send(self, fields: dict[str, Any]) -> None:
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkMessage

        message = MavlinkMessage(
            message_name="LANDING_TARGET",
            system_id=self._ids[0],
            component_id=self._ids[1],
            target_system_id=0,
            target_component_id=0,
            fields_json=json.dumps(fields),
        )
        await self._direct.send_message(message)
        self.sent += 1
