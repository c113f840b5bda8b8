"""The surface under a vehicle: the pad on the moving rover, or the ground around it.

The pad is a square of ``pad_size_m`` on the rover's top at the rover's
height, turning with its heading; a vehicle resting on it is carried by the
velocity of the pad's point under it (rover velocity + yaw rate × lever arm).
"""

from __future__ import annotations

import math

from emulator.px4.world import SurfaceSample
from rover_link.messages import RoverState

GROUND = SurfaceSample(0.0)


def pad_or_ground(rover: RoverState, pad_size_m: float, x_m: float, y_m: float) -> SurfaceSample:
    """The surface at world (x, y) with the rover where ``rover`` says."""
    dx, dy = x_m - rover.position_m[0], y_m - rover.position_m[1]
    c, s = math.cos(rover.heading_rad), math.sin(rover.heading_rad)
    half = pad_size_m / 2.0
    if abs(c * dx + s * dy) <= half and abs(-s * dx + c * dy) <= half:
        w = rover.yaw_rate_radps
        vx, vy, vz = rover.velocity_mps
        return SurfaceSample(rover.position_m[2], (vx - w * dy, vy + w * dx, vz))
    return GROUND
