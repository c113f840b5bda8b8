"""PX4's offboard input (FlightTaskOffboard + the attitude/rate setpoint path), one vehicle.

Holds the companion's latest setpoint and when it came, from which PX4
decides whether offboard control is present (Offboard may be entered, and
stays, only while the last setpoint is younger than COM_OF_LOSS_T). Forms taken so far: an attitude
+ thrust (SET_ATTITUDE_TARGET with rates ignored, MAVSDK's
``set_attitude``; in process ``Px4Autopilot.offboard_attitude``) flown
straight by the attitude loop, and body rates + thrust (MAVSDK's
``set_attitude_rate``), integrated to an attitude from the one held when
Offboard was entered; and a trajectory setpoint (SET_POSITION_TARGET_LOCAL_NED
/ GLOBAL_INT: position, velocity, acceleration in any combination, yaw or
yaw rate; MAVSDK's ``set_position_ned``, ``set_velocity_ned``,
``set_velocity_body``, ``set_acceleration_ned``...) flown by PX4's position
controller with its limits, as FlightTaskOffboard hands it on. All in
project frames (world ENU, body FLU).
"""

from __future__ import annotations

import math

from companion.messages import AttitudeSetpoint
from emulator.px4.params import Px4Params
from emulator.px4.position_control import TrajectorySetpoint
from emulator.quadrotor import wrap_angle

Vec3 = tuple[float, float, float]


def body_rates_from_euler_rates(
    roll: float, pitch: float, d_roll: float, d_pitch: float, d_yaw: float
) -> Vec3:
    """Body rates (p, q, r) of ZYX Euler angle rates; valid for FLU/ENU and FRD/NED alike."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    return (d_roll - sp * d_yaw, cr * d_pitch + sr * cp * d_yaw, -sr * d_pitch + cr * cp * d_yaw)


def euler_rates_from_body_rates(roll: float, pitch: float, rates: Vec3) -> Vec3:
    """Inverse of ``body_rates_from_euler_rates`` (singular at ±90° pitch, clamped away)."""
    p, q, r = rates
    sr, cr = math.sin(roll), math.cos(roll)
    cp = max(math.cos(pitch), 1e-3)
    tp = math.sin(pitch) / cp
    return (p + (q * sr + r * cr) * tp, q * cr - r * sr, (q * sr + r * cr) / cp)


class Offboard:
    """The offboard setpoint of one vehicle and the stream it arrives in."""

    __slots__ = (
        "_rate_attitude",
        "attitude",
        "last_t_s",
        "rates",
        "thrust",
        "trajectory",
        "yaw_rate_radps",
    )

    def __init__(self) -> None:
        self.last_t_s = -math.inf
        self.attitude: AttitudeSetpoint | None = None
        self.rates: Vec3 | None = None
        self.thrust = 0.0
        self._rate_attitude: Vec3 | None = None
        self.trajectory: TrajectorySetpoint | None = None
        self.yaw_rate_radps = math.nan

    @property
    def has_setpoint(self) -> bool:
        return self.attitude is not None or self.rates is not None or self.trajectory is not None

    def _arrived(self, t_s: float) -> None:
        self.last_t_s = t_s

    def set_attitude(self, t_s: float, setpoint: AttitudeSetpoint) -> None:
        """An attitude + thrust setpoint (thrust clamped to 0..1 by the airframe)."""
        self._arrived(t_s)
        self.attitude, self.rates, self.trajectory = setpoint, None, None
        self.thrust = setpoint.thrust
        self._rate_attitude = None

    def set_rates(self, t_s: float, rates_flu: Vec3, thrust: float) -> None:
        """Body rates (FLU, rad/s) + thrust."""
        self._arrived(t_s)
        self.attitude, self.rates, self.trajectory = None, rates_flu, None
        self.thrust = thrust

    def set_trajectory(
        self, t_s: float, setpoint: TrajectorySetpoint, yaw_rate_radps: float = math.nan
    ) -> None:
        """A position / velocity / acceleration setpoint (NaN: not controlled), world ENU.

        ``setpoint.yaw_rad`` NaN with a finite ``yaw_rate_radps`` turns at that
        rate (world, counter-clockwise); both NaN keeps the heading.
        """
        self._arrived(t_s)
        previous = self.trajectory
        if setpoint.yaw_rad != setpoint.yaw_rad and previous is not None:
            setpoint.yaw_rad = previous.yaw_rad  # keeps integrating a yaw rate
        self.attitude, self.rates, self.trajectory = None, None, setpoint
        self.yaw_rate_radps = yaw_rate_radps

    def stream_ok(self, now_s: float, params: Px4Params) -> bool:
        """PX4's offboard availability: a setpoint younger than COM_OF_LOSS_T.

        That is what PX4's commander checks (offboard_control_mode's timestamp),
        so MAVSDK's ``set_*`` then ``start()`` at once is accepted; the docs'
        "more than 2 Hz" is what keeps it younger than that afterwards.
        """
        return now_s - self.last_t_s <= params.com_of_loss_t_s

    def entered(self) -> None:
        """Offboard was (re-)entered: body rates integrate from the attitude held now."""
        self._rate_attitude = None

    def output(
        self, t_s: float, dt: float, euler: Vec3, max_tilt_rad: float
    ) -> AttitudeSetpoint | None:
        """What the attitude loop flies this step, or None without a setpoint."""
        if self.attitude is not None:
            return self.attitude
        if self.rates is None:
            return None
        if self._rate_attitude is None:
            self._rate_attitude = euler
        roll, pitch, yaw = self._rate_attitude
        d_roll, d_pitch, d_yaw = euler_rates_from_body_rates(roll, pitch, self.rates)
        roll = max(-max_tilt_rad, min(max_tilt_rad, roll + d_roll * dt))
        pitch = max(-max_tilt_rad, min(max_tilt_rad, pitch + d_pitch * dt))
        yaw = wrap_angle(yaw + d_yaw * dt)
        self._rate_attitude = (roll, pitch, yaw)
        return AttitudeSetpoint(t_s, roll, pitch, yaw, d_yaw, self.thrust)
