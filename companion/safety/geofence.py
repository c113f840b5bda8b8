"""Where the companion may take the vehicle: a ceiling, a floor, a leash to the pad.

A breach means the companion's own control has gone wrong (the landing
never needs any of these), so the answer is not to fly back — that would
trust the part that failed — but to hand the vehicle to PX4 Hold
(``fault_table``). Heights are the telemetry's z, above the ground the
vehicle's frame is zeroed on. The floor does not apply close to the pad
while landing or taking off, where being low is the point; the leash
applies only while the UAV follows the rover (waiting or landing), not on
its way to the goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.messages import FlightMode, TargetEstimate, VehicleTelemetry
from companion.safety.fault_table import Condition

NEAR_PAD_MODES = (FlightMode.LAND, FlightMode.HOVER_TRACK, FlightMode.TAKEOFF, FlightMode.LANDED)
FOLLOWING_MODES = (FlightMode.HOVER_TRACK, FlightMode.LAND)


@dataclass(frozen=True)
class GeofenceConfig:
    ceiling_m: float = 60.0
    floor_m: float = 1.0
    floor_radius_m: float = 4.0
    """The floor is lifted within this horizontal distance of the estimated pad."""
    max_distance_m: float = 100.0


@dataclass(frozen=True)
class Breach:
    condition: Condition
    detail: str


def check_geofence(
    config: GeofenceConfig,
    telemetry: VehicleTelemetry,
    mode: FlightMode,
    estimate: TargetEstimate | None,
) -> Breach | None:
    """The fence this state breaches, or None (on the ground nothing is breached)."""
    if telemetry.landed:
        return None
    z = telemetry.position_m[2]
    if z > config.ceiling_m:
        return Breach(Condition.GEOFENCE_CEILING, f"at {z:.1f} m, ceiling {config.ceiling_m:g} m")
    # Near the pad, a prediction is as good as a fix: the last metre of a landing is
    # flown on one (the pad is below the forward-tilted camera).
    pad_distance = None
    if estimate is not None:
        pad_distance = math.hypot(estimate.rel_position_m[0], estimate.rel_position_m[1])
    near_pad = (
        mode in NEAR_PAD_MODES
        and pad_distance is not None
        and pad_distance <= config.floor_radius_m
    )
    if z < config.floor_m and not near_pad and mode is not FlightMode.TAKEOFF:
        return Breach(
            Condition.GEOFENCE_FLOOR,
            f"at {z:.2f} m, floor {config.floor_m:g} m, "
            + ("pad not in view" if pad_distance is None else f"{pad_distance:.1f} m from the pad"),
        )
    if (
        mode in FOLLOWING_MODES
        and estimate is not None
        and estimate.valid
        and pad_distance is not None
        and pad_distance > config.max_distance_m
    ):
        return Breach(
            Condition.GEOFENCE_DISTANCE,
            f"{pad_distance:.0f} m from the pad, limit {config.max_distance_m:g} m",
        )
    return None
