"""The 'truth' estimator: the pad relative to the UAV straight from a perfect rover state.

A debugging aid (SPEC §5.1 estimator = "truth"): fed the emulator's ground
truth it shows what the controller does with perfect knowledge, so a failure
with vision or the cooperative estimator can be blamed on estimation, not
control.
"""

from __future__ import annotations

from companion.messages import CameraFrame, RoverState, TargetEstimate, VehicleTelemetry


def relative_estimate(
    rover: RoverState, telemetry: VehicleTelemetry, source: str = "truth"
) -> TargetEstimate:
    p, q = rover.position_m, telemetry.position_m
    v, w = rover.velocity_mps, telemetry.velocity_mps
    return TargetEstimate(
        t_s=telemetry.t_s,
        source=source,
        rel_position_m=(p[0] - q[0], p[1] - q[1], p[2] - q[2]),
        rel_velocity_mps=(v[0] - w[0], v[1] - w[1], v[2] - w[2]),
        rover_acceleration_mps2=rover.acceleration_mps2,
        rover_heading_rad=rover.heading_rad,
        rover_yaw_rate_radps=rover.yaw_rate_radps,
        valid=True,
    )


class TruthEstimator:
    source = "truth"

    def update(
        self, telemetry: VehicleTelemetry, frame: CameraFrame | None, rover: RoverState | None
    ) -> TargetEstimate | None:
        return None if rover is None else relative_estimate(rover, telemetry)
