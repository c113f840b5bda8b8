"""From the virtual input U to what PX4 is given: roll, pitch, yaw, normalised thrust.

Eq. 12–14 with the paper's typo fixed (SPEC §3): θ = (a_rx − u1)/g,
φ = (u2 − a_ry)/g, T = m(a_rz − u3) + m g, all in the UAV's heading frame.
Normalised thrust = T/(m g) × hover thrust (PX4's MPC_THR_HOVER).

Deviations, each because the small-angle model of eq. 9 stops holding at the
tilts a 4–10 m/s rover needs: the tilt is the exact angle of the demanded
acceleration (atan instead of the small-angle ratio), and the thrust is
divided by cos φ cos θ so a tilted UAV does not sink. Both are clamped.
The yaw command ω = ω_r − u4 becomes an absolute yaw setpoint one attitude
time constant ahead, which is how an attitude-mode autopilot follows a rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.control.error_state import wrap_angle

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class AttitudeLimits:
    max_tilt_deg: float = 35.0
    max_yaw_rate_dps: float = 90.0
    min_thrust: float = 0.08
    max_thrust: float = 0.95
    hover_thrust: float = 0.5
    yaw_lead_s: float = 0.15


@dataclass(frozen=True)
class AttitudeCommand:
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    yaw_rate_radps: float
    thrust: float


def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


def attitude_from_input(
    u: tuple[float, float, float, float],
    rover_accel_heading_frame: tuple[float, float, float],
    rover_yaw_rate_radps: float,
    yaw_rad: float,
    limits: AttitudeLimits,
) -> AttitudeCommand:
    """Map U (relative accelerations, relative yaw rate) to an attitude setpoint."""
    a_rx, a_ry, a_rz = rover_accel_heading_frame
    accel_x = a_rx - u[0]
    accel_y = a_ry - u[1]
    max_tilt = math.radians(limits.max_tilt_deg)
    # What the feed-forward asks horizontally (the rover's acceleration and the drag of
    # the UAV's own speed) is what keeping up takes: the lift it needs at the tilt limit
    # comes before a descent's demand. At 20 m/s drag is 5 m/s², so a descent may take at
    # most g − 5/tan 35° = 2.7 m/s² off the lift; asked for more, the tilt clamp cut the
    # horizontal force instead and the UAV fell behind the pad while it sank.
    keep_up = min(GRAVITY_MPS2, math.hypot(a_rx, a_ry) / math.tan(max_tilt))
    lift = max(0.2 * GRAVITY_MPS2, keep_up, GRAVITY_MPS2 + a_rz - u[2])
    pitch = _clamp(math.atan2(accel_x, lift), max_tilt)
    roll = _clamp(math.atan2(-accel_y * math.cos(pitch), lift), max_tilt)
    thrust_ratio = lift / GRAVITY_MPS2 / (math.cos(roll) * math.cos(pitch))
    thrust = max(limits.min_thrust, min(limits.max_thrust, thrust_ratio * limits.hover_thrust))
    yaw_rate = _clamp(rover_yaw_rate_radps - u[3], math.radians(limits.max_yaw_rate_dps))
    return AttitudeCommand(
        roll_rad=roll,
        pitch_rad=pitch,
        yaw_rad=wrap_angle(yaw_rad + yaw_rate * limits.yaw_lead_s),
        yaw_rate_radps=yaw_rate,
        thrust=thrust,
    )
