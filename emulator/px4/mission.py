"""PX4's Mission mode for a multicopter: fly the uploaded items in order (navigator/mission).

Items arrive from the mission protocol (``mavlink_mission``) already in the
world frame. Navigation items: WAYPOINT (hold ``param1`` s there), TAKEOFF,
LOITER_TIME, LOITER_UNLIM, LAND, RETURN_TO_LAUNCH (PX4 switches to Return);
DO_CHANGE_SPEED sets the cruise speed; other DO items are passed over. A
waypoint is reached within ``NAV_ACC_RAD`` (or the item's acceptance radius)
horizontally and ``NAV_MC_ALT_RAD`` vertically. Started on the ground, the
mission first takes off straight up to the first item's altitude (at least
``MIS_TAKEOFF_ALT``), as PX4 does. After the last item PX4 holds there,
still in Mission mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from emulator.px4.params import Px4Params
from emulator.px4.position_control import NAN, TrajectorySetpoint
from emulator.px4.world import Vec3

NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
DO_CHANGE_SPEED = 178
NAV_COMMANDS = (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND)


@dataclass(frozen=True)
class MissionItem:
    """One mission item in the world frame (x, y, z NaN where the item gives none)."""

    command: int
    position_m: Vec3
    param1: float = 0.0
    param2: float = 0.0
    param4: float = NAN
    """Yaw (rad, NED heading) for waypoints; NaN keeps the heading."""


class Mission:
    """The uploaded mission and where the vehicle is in it."""

    def __init__(self) -> None:
        self.items: list[MissionItem] = []
        self.current = 0
        self.reached: list[int] = []
        """Indices reached, in order (MISSION_ITEM_REACHED to send); the link drains it."""
        self._takeoff_z_m: float | None = None
        self._hold_until_s: float | None = None
        self._cruise_mps: float | None = None

    @property
    def valid(self) -> bool:
        return bool(self.items)

    @property
    def finished(self) -> bool:
        return self.current >= len(self.items)

    def replace(self, items: list[MissionItem]) -> None:
        self.items = list(items)
        self.current = 0
        self._cruise_mps = None

    def set_current(self, index: int) -> bool:
        if not 0 <= index < max(1, len(self.items)):
            return False
        self.current = index
        self._hold_until_s = None
        return True

    def start(self, params: Px4Params, landed: bool, ground_z_m: float) -> None:
        """Mission mode entered: from the ground it first takes off (PX4 inserts the take-off)."""
        self._hold_until_s = None
        self._takeoff_z_m = None
        if self.finished:
            self.current = 0
        if landed:
            z = next(
                (
                    i.position_m[2]
                    for i in self.items[self.current :]
                    if i.position_m[2] == i.position_m[2]
                ),
                NAN,
            )
            target = ground_z_m + params.mis_takeoff_alt_m
            self._takeoff_z_m = max(target, z) if z == z else target

    def _advance(self) -> None:
        self.reached.append(self.current)
        self.current += 1
        self._hold_until_s = None

    def update(
        self, params: Px4Params, t_s: float, position_m: Vec3, sp: TrajectorySetpoint
    ) -> str | None:
        """Steer ``sp`` for this step; returns "rtl" or "land" when PX4 changes mode for an item."""
        x, y, z = position_m
        if self._takeoff_z_m is not None:
            if sp.z_m != self._takeoff_z_m:
                sp.hold_at(x, y, self._takeoff_z_m, sp.yaw_rad)
            sp.max_climb_mps = params.mpc_tko_speed_mps
            if z < self._takeoff_z_m - params.nav_mc_alt_rad_m:
                return None
            self._takeoff_z_m = None
        while not self.finished:
            item = self.items[self.current]
            if item.command == DO_CHANGE_SPEED:
                if item.param2 > 0.0:
                    self._cruise_mps = item.param2
                self._advance()
                continue
            if item.command == NAV_RETURN_TO_LAUNCH:
                self._advance()
                return "rtl"
            if item.command not in (*NAV_COMMANDS, NAV_TAKEOFF):
                self._advance()  # camera, gimbal, ...: nothing to fly
                continue
            break
        if self.finished:
            return None  # PX4 holds at the last waypoint
        item = self.items[self.current]
        tx, ty, tz = item.position_m
        tx = x if tx != tx else tx
        ty = y if ty != ty else ty
        tz = z if tz != tz else tz
        if item.command == NAV_TAKEOFF:
            tx, ty = sp.x_m if sp.x_m == sp.x_m else x, sp.y_m if sp.y_m == sp.y_m else y
        yaw = math.pi / 2 - item.param4 if math.isfinite(item.param4) else sp.yaw_rad
        sp.hold_at(tx, ty, tz, yaw)
        sp.max_xy_speed_mps = self._cruise_mps or params.mpc_xy_cruise_mps
        sp.max_climb_mps = params.mpc_z_v_auto_up_mps
        sp.max_descent_mps = params.mpc_z_v_auto_dn_mps
        radius = item.param2 if item.command == NAV_WAYPOINT and item.param2 > 0 else None
        arrived = (
            math.hypot(tx - x, ty - y) <= (radius or params.nav_acc_rad_m)
            and abs(tz - z) <= params.nav_mc_alt_rad_m
        )
        if item.command == NAV_LAND:
            if math.hypot(tx - x, ty - y) <= params.nav_acc_rad_m:
                self._advance()
                return "land"
            return None
        if not arrived:
            return None
        hold = item.param1 if item.command in (NAV_WAYPOINT, NAV_LOITER_TIME) else 0.0
        if item.command == NAV_LOITER_UNLIM:
            return None
        if self._hold_until_s is None:
            self._hold_until_s = t_s + max(0.0, hold)
        if t_s >= self._hold_until_s:
            self._advance()
        return None
