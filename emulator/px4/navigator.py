"""PX4's navigator for a multicopter: what Takeoff, Hold, Land, Return and Position fly.

Each AUTO mode becomes a trajectory setpoint for the position controller,
in the autopilot's *estimated* local frame (a real PX4's setpoints live
there too, so an estimate that drifts moves the held point with it):

* Takeoff climbs straight up at ``MPC_TKO_SPEED`` to ``MIS_TAKEOFF_ALT``
  above the ground (or the altitude the command gives) and reports done
  within ``NAV_MC_ALT_RAD`` (0.8 m) of it, where PX4 goes on to Hold at
  that altitude (the SITL log: Hold from 1.74 m of a 2.5 m take-off). From the ground
  it first spools up (``COM_SPOOLUP_TIME``, motors idle) and then ramps the
  climb-rate setpoint over ``MPC_TKO_RAMP_T`` from the rate that asks for
  no thrust (−g / MPC_Z_VEL_P_ACC) up to MPC_TKO_SPEED, as PX4's
  TakeoffHandling does, so the thrust rises smoothly and it lifts off part
  way through the ramp.
* Hold (AUTO_LOITER) and Position with centred sticks brake to a stop at
  ``MPC_ACC_HOR`` and hold that point; DO_REPOSITION moves the held point.
* Land descends at ``MPC_Z_VEL_MAX_DN`` above ``MPC_LAND_ALT1``, at
  ``MPC_LAND_SPEED`` below ``MPC_LAND_ALT2`` and gradually in between
  (PX4's ``math::gradual``), holding its horizontal position.
* Mission: ``emulator.px4.mission``; Precision Land: ``emulator.px4.precland``.
* Return (RTL): climb to the return altitude (``RTL_RETURN_ALT`` above
  home, lowered inside the ``RTL_CONE_ANG`` cone near home), fly home,
  descend to ``RTL_DESCEND_ALT``, wait ``RTL_LAND_DELAY``, land.
"""

from __future__ import annotations

import enum
import math

from emulator.px4 import modes as px4_modes
from emulator.px4.mission import Mission
from emulator.px4.modes import Px4Mode
from emulator.px4.params import Px4Params
from emulator.px4.position_control import NAN, TrajectorySetpoint
from emulator.px4.precland import PrecisionLanding
from emulator.quadrotor import GRAVITY_MPS2

Vec3 = tuple[float, float, float]


class RtlPhase(enum.Enum):
    CLIMB = "climb"
    RETURN = "return"
    DESCEND = "descend"
    LOITER = "loiter"
    LAND = "land"


def gradual(value: float, x_low: float, x_high: float, y_low: float, y_high: float) -> float:
    """PX4's ``math::gradual``: y_low below x_low, y_high above x_high, linear between."""
    if value <= x_low:
        return y_low
    if value >= x_high:
        return y_high
    return y_low + (y_high - y_low) * (value - x_low) / (x_high - x_low)


def land_speed_mps(params: Px4Params, height_above_ground_m: float) -> float:
    """The descent rate PX4's Land flies at this height (MPC_LAND_ALT1/ALT2, MPC_LAND_SPEED)."""
    p = params
    return gradual(
        height_above_ground_m,
        p.mpc_land_alt2_m,
        max(p.mpc_land_alt1_m, p.mpc_land_alt2_m),
        p.mpc_land_speed_mps,
        max(p.mpc_z_v_auto_dn_mps, p.mpc_land_speed_mps),
    )


class Navigator:
    """Targets of the AUTO modes (and of Position with centred sticks) for one vehicle."""

    def __init__(self, position_m: Vec3, yaw_rad: float, home_m: Vec3) -> None:
        self.setpoint = TrajectorySetpoint().hold_at(*position_m, yaw_rad)
        self.home_m = home_m
        self.mission = Mission()
        self.precland = PrecisionLanding()
        self._takeoff_ramp_from_s: float | None = None
        self.precland_mode = 2
        """PRECISION_LAND_MODE of the next Precision Land: 1 opportunistic, 2 required."""
        self.rtl_phase = RtlPhase.CLIMB
        self._rtl_alt_m = 0.0
        self._loiter_until_s = 0.0

    def brake_and_hold(
        self, params: Px4Params, position_m: Vec3, velocity_mps: Vec3, yaw_rad: float
    ) -> None:
        """Hold where the vehicle comes to rest braking at MPC_ACC_HOR from its speed now."""
        vx, vy = velocity_mps[0], velocity_mps[1]
        k = math.hypot(vx, vy) / (2.0 * params.hold_brake_accel_mps2)
        x, y = position_m[0] + vx * k, position_m[1] + vy * k
        self.setpoint.hold_at(x, y, position_m[2], yaw_rad)

    def enter(
        self,
        mode: Px4Mode,
        params: Px4Params,
        position_m: Vec3,
        velocity_mps: Vec3,
        yaw_rad: float,
    ) -> None:
        """PX4's navigator activating ``mode``: set the targets it flies to."""
        if mode in (px4_modes.HOLD, px4_modes.AUTO_LAND, px4_modes.POSCTL):
            self.brake_and_hold(params, position_m, velocity_mps, yaw_rad)
        elif mode == px4_modes.AUTO_PRECLAND:
            self.brake_and_hold(params, position_m, velocity_mps, yaw_rad)
            self.precland.start(self.precland_mode)
        elif mode == px4_modes.AUTO_RTL:
            self.brake_and_hold(params, position_m, velocity_mps, yaw_rad)
            self.rtl_phase = RtlPhase.CLIMB
            self._rtl_alt_m = self._return_altitude(params, position_m)
        else:
            self.setpoint.hold_at(*position_m, yaw_rad)

    def takeoff(
        self,
        position_m: Vec3,
        yaw_rad: float,
        target_z_m: float,
        from_ground_at_s: float | None = None,
    ) -> None:
        """Climb straight up to world height ``target_z_m`` (spool-up + ramp from the ground)."""
        self.setpoint.hold_at(position_m[0], position_m[1], target_z_m, yaw_rad)
        self._takeoff_ramp_from_s = from_ground_at_s
        self._takeoff_z_m = target_z_m

    def reposition(
        self, params: Px4Params, x_m: float, y_m: float, z_m: float, yaw_rad: float
    ) -> None:
        """DO_REPOSITION: the held point moves (NaN keeps that coordinate or the yaw)."""
        sp = self.setpoint
        sp.hold_at(
            x_m if math.isfinite(x_m) else sp.x_m,
            y_m if math.isfinite(y_m) else sp.y_m,
            z_m if math.isfinite(z_m) else sp.z_m,
            yaw_rad if math.isfinite(yaw_rad) else sp.yaw_rad,
        )
        _auto_limits(params, sp)

    @staticmethod
    def _takeoff_ramp(params: Px4Params, elapsed_s: float) -> float | None:
        """The climb-rate setpoint during spool-up and ramp, or None once the ramp is over."""
        p = params
        start = -GRAVITY_MPS2 / max(p.mpc_z_vel_p_acc, 1e-3)  # asks for no thrust at rest
        if elapsed_s < p.com_spoolup_time_s:
            return start
        into = elapsed_s - p.com_spoolup_time_s
        if into >= p.mpc_tko_ramp_t_s:
            return None
        return start + (p.mpc_tko_speed_mps - start) * into / p.mpc_tko_ramp_t_s

    def _return_altitude(self, params: Px4Params, position_m: Vec3) -> float:
        """PX4's RTL altitude: RTL_RETURN_ALT above home, lowered in the cone, never a descent."""
        p = params
        hx, hy, hz = self.home_m
        distance = math.hypot(position_m[0] - hx, position_m[1] - hy)
        return_alt = hz + p.rtl_return_alt_m
        if distance <= p.nav_acc_rad_m:
            return_alt = hz + 2.0 * distance
        elif 0.0 < p.rtl_cone_ang_deg < 90.0:
            cone = hz + distance / math.tan(math.radians(max(1.0, p.rtl_cone_ang_deg)))
            return_alt = max(min(cone, return_alt), hz + 2.0 * p.nav_acc_rad_m)
        return max(return_alt, position_m[2])

    def update(
        self,
        mode: Px4Mode,
        params: Px4Params,
        t_s: float,
        position_m: Vec3,
        height_above_ground_m: float,
    ) -> tuple[TrajectorySetpoint, str | None]:
        """This step's setpoint for ``mode``, and the mode PX4 goes on to, if it changes.

        "hold" after a take-off, "rtl" / "land" for a mission's return or land item.
        """
        sp = self.setpoint
        if mode == px4_modes.AUTO_MISSION:
            return sp, self.mission.update(params, t_s, position_m, sp)
        if mode == px4_modes.AUTO_TAKEOFF:
            sp.max_climb_mps = params.mpc_tko_speed_mps
            if self._takeoff_ramp_from_s is not None:
                ramp = self._takeoff_ramp(params, t_s - self._takeoff_ramp_from_s)
                if ramp is not None:
                    sp.z_m, sp.vz_mps = NAN, ramp
                    return sp, None
                self._takeoff_ramp_from_s = None
                sp.z_m, sp.vz_mps = self._takeoff_z_m, NAN
            done = position_m[2] >= sp.z_m - params.nav_mc_alt_rad_m
            return sp, "hold" if done else None
        if mode == px4_modes.AUTO_LAND:
            sp.z_m = NAN
            sp.vz_mps = -land_speed_mps(params, height_above_ground_m)
            return sp, None
        if mode == px4_modes.AUTO_RTL:
            return self._rtl(params, t_s, position_m, height_above_ground_m), None
        if mode == px4_modes.AUTO_PRECLAND:
            speed = land_speed_mps(params, height_above_ground_m)
            self.precland.update(params, t_s, position_m, height_above_ground_m, sp, speed)
            return sp, None
        return sp, None

    def _rtl(
        self, params: Px4Params, t_s: float, position_m: Vec3, height_above_ground_m: float
    ) -> TrajectorySetpoint:
        sp = self.setpoint
        _auto_limits(params, sp)
        hx, hy, hz = self.home_m
        x, y, z = position_m
        phase = self.rtl_phase
        if phase is RtlPhase.CLIMB:
            sp.z_m = self._rtl_alt_m
            if z >= self._rtl_alt_m - params.nav_mc_alt_rad_m:
                phase = RtlPhase.RETURN
        if phase is RtlPhase.RETURN:
            sp.x_m, sp.y_m, sp.z_m = hx, hy, self._rtl_alt_m
            if math.hypot(x - hx, y - hy) <= params.nav_acc_rad_m:
                phase = RtlPhase.DESCEND
        if phase is RtlPhase.DESCEND:
            sp.x_m, sp.y_m = hx, hy
            sp.z_m = min(self._rtl_alt_m, hz + params.rtl_descend_alt_m)
            if z <= sp.z_m + params.nav_mc_alt_rad_m:
                phase = RtlPhase.LOITER
                self._loiter_until_s = t_s + max(0.0, params.rtl_land_delay_s)
        if phase is RtlPhase.LOITER and t_s >= self._loiter_until_s:
            phase = RtlPhase.LAND
        if phase is RtlPhase.LAND:
            sp.x_m, sp.y_m, sp.z_m = hx, hy, NAN
            sp.vz_mps = -land_speed_mps(params, height_above_ground_m)
        self.rtl_phase = phase
        return sp


def _auto_limits(params: Px4Params, sp: TrajectorySetpoint) -> None:
    """The auto modes' speeds: MPC_XY_CRUISE, MPC_Z_V_AUTO_UP / _DN."""
    sp.max_xy_speed_mps = params.mpc_xy_cruise_mps
    sp.max_climb_mps = params.mpc_z_v_auto_up_mps
    sp.max_descent_mps = params.mpc_z_v_auto_dn_mps
