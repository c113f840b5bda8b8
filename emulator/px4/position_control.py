"""PX4's multicopter position controller (``mc_pos_control``) reduced to the point mass.

The cascade is PX4's ``PositionControl``: position error → velocity
setpoint (P, ``MPC_XY_P`` / ``MPC_Z_P``, plus any feed-forward velocity,
limited by ``MPC_XY_VEL_MAX`` and ``MPC_Z_VEL_MAX_UP/DN``) → acceleration
(PID on the velocity error, ``MPC_*_VEL_P_ACC`` / ``_I_ACC`` / ``_D_ACC``, plus any
feed-forward acceleration) → thrust vector, tilt-limited by
``MPC_TILTMAX_AIR`` → roll, pitch and collective thrust through the hover
thrust. A setpoint component that is NaN is not controlled, as in PX4's
``trajectory_setpoint``: NaN position with a velocity is velocity control,
NaN position and velocity with an acceleration is acceleration control.

It flies on the state it is given, which is the autopilot's *estimate*
(``Px4Autopilot(estimate=...)``), as a real PX4 does. Python floats only:
it runs every physics step in Hold, Position, Land and RTL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from emulator.px4.params import Px4Params
from emulator.quadrotor import GRAVITY_MPS2

NAN = math.nan
_VERTICAL_INTEGRAL_LIMIT_MPS2 = GRAVITY_MPS2
"""PX4 bounds the vertical velocity integrator by one g (PositionControl::_velocityControl)."""


@dataclass(slots=True)
class TrajectorySetpoint:
    """PX4's trajectory_setpoint in the world frame (ENU): NaN = not controlled.

    ``max_climb_mps`` / ``max_descent_mps`` / ``max_xy_speed_mps`` further
    limit the velocity setpoint (take-off climbs at MPC_TKO_SPEED, the auto
    modes cruise at MPC_XY_CRUISE); ``yaw_rad`` is the heading to hold (world,
    from east).
    """

    x_m: float = NAN
    y_m: float = NAN
    z_m: float = NAN
    vx_mps: float = NAN
    vy_mps: float = NAN
    vz_mps: float = NAN
    ax_mps2: float = NAN
    ay_mps2: float = NAN
    az_mps2: float = NAN
    yaw_rad: float = 0.0
    max_climb_mps: float = math.inf
    max_descent_mps: float = math.inf
    max_xy_speed_mps: float = math.inf

    def hold_at(self, x_m: float, y_m: float, z_m: float, yaw_rad: float) -> TrajectorySetpoint:
        """Position hold at a point (velocity and acceleration free), in place; returns self."""
        self.x_m, self.y_m, self.z_m = x_m, y_m, z_m
        self.vx_mps = self.vy_mps = self.vz_mps = NAN
        self.ax_mps2 = self.ay_mps2 = self.az_mps2 = NAN
        self.yaw_rad = yaw_rad
        self.max_climb_mps = self.max_descent_mps = self.max_xy_speed_mps = math.inf
        return self


def _finite_or_zero(value: float) -> float:
    return value if value == value else 0.0  # NaN is the only value unequal to itself


class PositionControl:
    """One vehicle's position controller: keeps the velocity integrator between steps."""

    __slots__ = ("_ix", "_iy", "_iz", "_last_vx", "_last_vy")

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Clear the integrator (PX4 does on a mode change and on landing)."""
        self._ix = self._iy = self._iz = 0.0
        self._last_vx = self._last_vy = NAN

    def update(
        self,
        params: Px4Params,
        position_m: tuple[float, float, float],
        velocity_mps: tuple[float, float, float],
        sp: TrajectorySetpoint,
        hover_thrust: float,
        max_tilt_deg: float,
        dt: float,
        heading_rad: float | None = None,
    ) -> tuple[float, float, float, float]:
        """(roll, pitch, yaw, thrust) in FLU for the attitude loop, from the estimated state.

        ``heading_rad`` is the vehicle's heading now: roll and pitch tilt the
        thrust the right way from *it* while the yaw still turns to the
        setpoint's, as PX4's attitude controller puts the thrust direction
        before the yaw (None: the setpoint's yaw).
        """
        p = params
        px, py, pz = position_m
        vx, vy, vz = velocity_mps
        # Position → velocity setpoint; a feed-forward velocity adds to it.
        vx_sp = _finite_or_zero(p.mpc_xy_p * (sp.x_m - px)) + _finite_or_zero(sp.vx_mps)
        vy_sp = _finite_or_zero(p.mpc_xy_p * (sp.y_m - py)) + _finite_or_zero(sp.vy_mps)
        speed = math.hypot(vx_sp, vy_sp)
        xy_max = min(p.mpc_xy_vel_max_mps, sp.max_xy_speed_mps)
        if speed > xy_max:
            scale = xy_max / speed
            vx_sp, vy_sp = vx_sp * scale, vy_sp * scale
        vz_sp = _finite_or_zero(p.mpc_z_p * (sp.z_m - pz)) + _finite_or_zero(sp.vz_mps)
        up = min(p.mpc_z_vel_max_up_mps, sp.max_climb_mps)
        down = min(p.mpc_z_vel_max_dn_mps, sp.max_descent_mps)
        vz_sp = max(-down, min(up, vz_sp))
        horizontal_velocity = sp.x_m == sp.x_m or sp.vx_mps == sp.vx_mps
        vertical_velocity = sp.z_m == sp.z_m or sp.vz_mps == sp.vz_mps

        # Velocity → acceleration (PI); a feed-forward acceleration adds to it.
        # The integrators hold acceleration (PX4's _vel_int): I × ∫ error dt. Horizontally they
        # are bounded by what the tilt limit can deliver (PX4's anti-reset windup stops them
        # where the tilt saturates), vertically by one g.
        tilt_max_deg = min(p.mpc_tiltmax_air_deg, max_tilt_deg)
        xy_limit = GRAVITY_MPS2 * math.tan(math.radians(tilt_max_deg))
        ax = ay = az = 0.0
        if vertical_velocity:
            ez = vz_sp - vz
            limit = _VERTICAL_INTEGRAL_LIMIT_MPS2
            self._iz = max(-limit, min(limit, self._iz + p.mpc_z_vel_i_acc * dt * ez))
            az = p.mpc_z_vel_p_acc * ez + self._iz
        if horizontal_velocity:
            ex, ey = vx_sp - vx, vy_sp - vy
            px_acc, py_acc = p.mpc_xy_vel_p_acc * ex, p.mpc_xy_vel_p_acc * ey
            # Anti-reset windup: while the tilt limit cuts the demand, the integrator waits.
            capacity = max(az + GRAVITY_MPS2, 0.1 * GRAVITY_MPS2) * (xy_limit / GRAVITY_MPS2)
            if math.hypot(px_acc + self._ix, py_acc + self._iy) < capacity:
                i = p.mpc_xy_vel_i_acc * dt
                self._ix = max(-xy_limit, min(xy_limit, self._ix + i * ex))
                self._iy = max(-xy_limit, min(xy_limit, self._iy + i * ey))
            ax, ay = px_acc + self._ix, py_acc + self._iy
            if self._last_vx == self._last_vx and dt > 0.0:  # D on the measured acceleration
                d = p.mpc_xy_vel_d_acc / dt
                ax -= d * (vx - self._last_vx)
                ay -= d * (vy - self._last_vy)
            self._last_vx, self._last_vy = vx, vy
        ax += _finite_or_zero(sp.ax_mps2)
        ay += _finite_or_zero(sp.ay_mps2)
        az += _finite_or_zero(sp.az_mps2)
        return attitude_from_acceleration(
            ax, ay, az, sp.yaw_rad, hover_thrust, tilt_max_deg, heading_rad
        )


def attitude_from_acceleration(
    ax: float,
    ay: float,
    az: float,
    yaw_rad: float,
    hover_thrust: float,
    tilt_max_deg: float,
    heading_rad: float | None = None,
) -> tuple[float, float, float, float]:
    """PX4's ``_accelerationControl``: the thrust vector for an acceleration, tilt-limited.

    Returns FLU (roll, pitch, yaw, normalised thrust) with thrust = |f| / g × hover;
    roll and pitch are about ``heading_rad`` (default ``yaw_rad``).
    """
    fx, fy, fz = ax, ay, max(az + GRAVITY_MPS2, 0.1 * GRAVITY_MPS2)
    horizontal = math.hypot(fx, fy)
    limit = fz * math.tan(math.radians(tilt_max_deg))
    if horizontal > limit:
        fx, fy = fx * limit / horizontal, fy * limit / horizontal
    frame = yaw_rad if heading_rad is None else heading_rad
    c, s = math.cos(frame), math.sin(frame)
    forward = c * fx + s * fy
    left = -s * fx + c * fy
    pitch = math.atan2(forward, fz)
    roll = math.atan2(-left, math.hypot(forward, fz))
    norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    thrust = max(0.0, min(1.0, norm / GRAVITY_MPS2 * hover_thrust))
    return roll, pitch, yaw_rad, thrust
