"""The PX4 parameters the emulated autopilot honours, under PX4's own names.

Each field of ``Px4Params`` stands for one PX4 parameter (its name in the
field's metadata, ``PX4_NAME``) and has that parameter's unit (seconds,
metres, m/s, degrees); the parameter protocol (``emulator.px4.mavlink_params``)
lists, reads and sets them by the PX4 name, and setting one changes what the
autopilot does from the next physics step on, because every module reads
``autopilot.params`` each step and never caches a value.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

PX4_NAME = "px4"
"""Field metadata key: the PX4 parameter's name."""


class OffboardLossAction(enum.IntEnum):
    """COM_OBL_RC_ACT: what PX4 switches to when offboard setpoints stop (PX4's values)."""

    POSITION = 0
    ALTITUDE = 1
    MANUAL = 2
    RETURN = 3
    LAND = 4
    HOLD = 5
    TERMINATE = 6
    DISARM = 7


def _p(px4_name: str, default: Any, doc: str) -> Any:
    return field(default=default, metadata={PX4_NAME: px4_name, "doc": doc})


@dataclass(frozen=True)
class Px4Params:
    """The PX4 parameters this emulation honours, named after the PX4 ones they stand for.

    Defaults are PX4's (v1.15, as the SITL log in shared/data/px4-ulog has
    them), except COM_OF_LOSS_T (PX4's documented 1 s; that SITL airframe sets
    5 s). Tilt is further limited by the airframe (VehicleSpec.max_tilt_deg,
    35° by default). COM_OBL_RC_ACT = 0 (Position) falls back to Hold when no
    RC is connected, as PX4's failsafe does when a mode cannot run. Frozen: a change is a
    new object (``with_px4``), so a reader never sees half an update.
    """

    com_of_loss_t_s: float = _p("COM_OF_LOSS_T", 1.0, "offboard setpoints older than this: lost")
    offboard_loss_action: OffboardLossAction = field(
        default=OffboardLossAction.POSITION,
        metadata={PX4_NAME: "COM_OBL_RC_ACT", "doc": "mode after offboard loss"},
    )
    mis_takeoff_alt_m: float = _p("MIS_TAKEOFF_ALT", 2.5, "take-off altitude above home")
    mpc_tko_speed_mps: float = _p("MPC_TKO_SPEED", 1.5, "take-off climb rate")
    mpc_tko_ramp_t_s: float = _p("MPC_TKO_RAMP_T", 3.0, "take-off thrust ramp")
    com_spoolup_time_s: float = _p("COM_SPOOLUP_TIME", 1.0, "motor spool-up before take-off")
    mpc_land_speed_mps: float = _p("MPC_LAND_SPEED", 0.7, "landing descent rate near the ground")
    mpc_land_alt1_m: float = _p("MPC_LAND_ALT1", 10.0, "above this height descend at full rate")
    mpc_land_alt2_m: float = _p("MPC_LAND_ALT2", 5.0, "below this height land at MPC_LAND_SPEED")
    mpc_z_vel_max_dn_mps: float = _p("MPC_Z_VEL_MAX_DN", 1.5, "maximum descent rate")
    mpc_z_vel_max_up_mps: float = _p("MPC_Z_VEL_MAX_UP", 3.0, "maximum climb rate")
    mpc_xy_vel_max_mps: float = _p("MPC_XY_VEL_MAX", 12.0, "maximum horizontal speed")
    mpc_xy_cruise_mps: float = _p("MPC_XY_CRUISE", 5.0, "horizontal speed of the auto modes")
    mpc_z_v_auto_up_mps: float = _p("MPC_Z_V_AUTO_UP", 3.0, "climb rate of the auto modes")
    mpc_z_v_auto_dn_mps: float = _p("MPC_Z_V_AUTO_DN", 1.5, "descent rate of the auto modes")
    mpc_tiltmax_air_deg: float = _p("MPC_TILTMAX_AIR", 45.0, "maximum tilt in flight")
    mpc_xy_p: float = _p("MPC_XY_P", 0.95, "horizontal position gain, 1/s")
    mpc_xy_vel_p_acc: float = _p("MPC_XY_VEL_P_ACC", 1.8, "horizontal velocity P, 1/s")
    mpc_xy_vel_i_acc: float = _p("MPC_XY_VEL_I_ACC", 0.4, "horizontal velocity I, 1/s²")
    mpc_xy_vel_d_acc: float = _p(
        "MPC_XY_VEL_D_ACC", 0.2, "horizontal velocity D (on the acceleration)"
    )
    mpc_z_p: float = _p("MPC_Z_P", 1.0, "vertical position gain, 1/s")
    mpc_z_vel_p_acc: float = _p("MPC_Z_VEL_P_ACC", 4.0, "vertical velocity P, 1/s")
    mpc_z_vel_i_acc: float = _p("MPC_Z_VEL_I_ACC", 2.0, "vertical velocity I, 1/s²")
    hold_brake_accel_mps2: float = _p("MPC_ACC_HOR", 3.0, "braking deceleration into Hold")
    land_detect_s: float = _p("LNDMC_TRIG_TIME", 1.0, "ground contact this long: landed")
    com_disarm_land_s: float = _p("COM_DISARM_LAND", 2.0, "disarm this long after landing")
    com_disarm_prflt_s: float = _p("COM_DISARM_PRFLT", 10.0, "disarm if armed and not flown")
    rtl_return_alt_m: float = _p("RTL_RETURN_ALT", 30.0, "RTL climbs to this above home")
    rtl_descend_alt_m: float = _p("RTL_DESCEND_ALT", 10.0, "RTL descends to this above home")
    rtl_land_delay_s: float = _p("RTL_LAND_DELAY", 0.0, "hover over home before landing")
    rtl_cone_ang_deg: float = _p("RTL_CONE_ANG", 45.0, "half angle of the return-altitude cone")
    nav_acc_rad_m: float = _p("NAV_ACC_RAD", 2.0, "horizontal acceptance radius of a waypoint")
    nav_mc_alt_rad_m: float = _p("NAV_MC_ALT_RAD", 0.8, "vertical acceptance radius of a waypoint")
    com_low_bat_act: int = _p("COM_LOW_BAT_ACT", 2, "battery failsafe: 0 warn, 2 Land, 3 Return")
    bat_low_thr: float = _p("BAT_LOW_THR", 0.15, "battery low (warning) below this charge")
    bat_crit_thr: float = _p("BAT_CRIT_THR", 0.07, "battery critical (failsafe) below this")
    bat_emergen_thr: float = _p("BAT_EMERGEN_THR", 0.05, "battery emergency (land) below this")
    gf_action: int = _p("GF_ACTION", 2, "geofence breach: 1 warn, 2 Hold, 3 Return, 4 Term, 5 Land")
    gf_max_hor_dist_m: float = _p("GF_MAX_HOR_DIST", 0.0, "geofence radius from home (0: off)")
    gf_max_ver_dist_m: float = _p("GF_MAX_VER_DIST", 0.0, "geofence height above home (0: off)")
    nav_rcl_act: int = _p("NAV_RCL_ACT", 2, "RC loss: 1 Hold, 2 Return, 3 Land, 5 Term, 6 Disarm")
    com_rc_loss_t_s: float = _p("COM_RC_LOSS_T", 0.5, "RC lost after this long without it")
    pld_btout_s: float = _p("PLD_BTOUT", 5.0, "precision landing: target lost after this")
    pld_hacc_rad_m: float = _p("PLD_HACC_RAD", 0.2, "precision landing: over the target within")
    pld_fappr_alt_m: float = _p("PLD_FAPPR_ALT", 0.1, "precision landing: final approach below")
    pld_srch_alt_m: float = _p("PLD_SRCH_ALT", 10.0, "precision landing: search altitude")
    pld_srch_tout_s: float = _p("PLD_SRCH_TOUT", 10.0, "precision landing: search this long")
    pld_max_srch: int = _p("PLD_MAX_SRCH", 3, "precision landing: searches before giving up")

    def with_px4(self, **values: float) -> Px4Params:
        """A copy with parameters changed by their PX4 names: ``with_px4(COM_OF_LOSS_T=0.5)``."""
        by_name = px4_fields()
        changes: dict[str, Any] = {}
        for name, value in values.items():
            f = by_name.get(name)
            if f is None:
                raise KeyError(f"{name} is not a PX4 parameter this emulation models")
            kind = type(getattr(self, f.name))
            changes[f.name] = kind(int(value)) if issubclass(kind, int) else float(value)
        return dataclasses.replace(self, **changes)

    def px4_values(self) -> Iterator[tuple[str, float, bool]]:
        """(PX4 name, value, is_integer) for every parameter, in PX4's alphabetical order."""
        for name, f in sorted(px4_fields().items()):
            value = getattr(self, f.name)
            yield name, float(value), isinstance(value, int)


def px4_fields() -> Mapping[str, dataclasses.Field[Any]]:
    """The dataclass field standing for each PX4 parameter name."""
    return _PX4_FIELDS


_PX4_FIELDS = {f.metadata[PX4_NAME]: f for f in dataclasses.fields(Px4Params)}
