"""The 'truth' estimator: the target estimate read straight off the emulator's ground truth.

A debugging aid (SPEC §5.1 estimator = "truth"): it shows what the
controller does with perfect knowledge, so a failure with vision or the
cooperative estimator can be blamed on estimation, not control.
"""

from __future__ import annotations

import numpy as np

from companion.messages import RoverState, TargetEstimate, VehicleTelemetry


def truth_estimate(rover: RoverState, telemetry: VehicleTelemetry) -> TargetEstimate:
    rel_p = np.subtract(rover.position_m, telemetry.position_m)
    rel_v = np.subtract(rover.velocity_mps, telemetry.velocity_mps)
    return TargetEstimate(
        t_s=telemetry.t_s,
        source="truth",
        rel_position_m=(float(rel_p[0]), float(rel_p[1]), float(rel_p[2])),
        rel_velocity_mps=(float(rel_v[0]), float(rel_v[1]), float(rel_v[2])),
        rover_acceleration_mps2=rover.acceleration_mps2,
        rover_heading_rad=rover.heading_rad,
        rover_yaw_rate_radps=rover.yaw_rate_radps,
        valid=True,
    )
