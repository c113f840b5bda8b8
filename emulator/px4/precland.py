"""PX4's precision landing (navigator/precland + landing_target_estimator), for a moving pad too.

A companion (coopland's ``companion run --landing-target``, an IR-LOCK, a
vision pipeline) streams LANDING_TARGET; the estimator here keeps the
target's position and velocity in the world frame (an alpha-beta filter on
the absolute positions PX4 gets with ``position_valid`` in LOCAL_NED, as
``landing_target_estimator`` with a moving target). Precision Land (entered
by NAV_LAND with param2 = 1 opportunistic or 2 required, DO_SET_MODE
AUTO.PRECLAND, or a mission's land item with that param2) runs PX4's
states:

* horizontal approach: at the present height, over the target (its
  velocity fed forward), until within ``PLD_HACC_RAD``;
* descend above target: at the landing speed (MPC_LAND_SPEED below
  MPC_LAND_ALT2), still tracking it; back to approach when it drifts out;
* final approach: below ``PLD_FAPPR_ALT`` it goes straight down, matching
  the target's velocity;
* target lost for ``PLD_BTOUT``: opportunistic mode lands normally where it
  is; required mode searches (climbs to ``PLD_SRCH_ALT``, waits
  ``PLD_SRCH_TOUT``, at most ``PLD_MAX_SRCH`` times), then lands normally.
"""

from __future__ import annotations

import enum
import math

from emulator.px4.params import Px4Params
from emulator.px4.position_control import NAN, TrajectorySetpoint
from emulator.px4.world import Vec3

OPPORTUNISTIC, REQUIRED = 1, 2
_ALPHA, _BETA = 0.5, 0.15
"""Gains of the target filter (position, velocity) per measurement."""


class PrecLandState(enum.Enum):
    HORIZONTAL_APPROACH = "horizontal_approach"
    DESCEND_ABOVE_TARGET = "descend_above_target"
    FINAL_APPROACH = "final_approach"
    SEARCH = "search"
    FALLBACK = "fallback"


class LandingTargetEstimator:
    """The target's world position and velocity from LANDING_TARGET measurements."""

    def __init__(self) -> None:
        self.t_s = -math.inf
        self.position_m: Vec3 = (NAN, NAN, NAN)
        self.velocity_mps: Vec3 = (0.0, 0.0, 0.0)
        self.measurements = 0

    def measure(self, t_s: float, position_m: Vec3) -> None:
        if self.measurements == 0 or t_s - self.t_s > 1.0:
            self.position_m, self.velocity_mps = position_m, (0.0, 0.0, 0.0)
        else:
            dt = max(t_s - self.t_s, 1e-3)
            px, py, pz = self.at(t_s)
            mx, my, mz = position_m
            rx, ry, rz = mx - px, my - py, mz - pz
            vx, vy, vz = self.velocity_mps
            self.position_m = (px + _ALPHA * rx, py + _ALPHA * ry, pz + _ALPHA * rz)
            k = _BETA / dt
            self.velocity_mps = (vx + k * rx, vy + k * ry, vz + k * rz)
        self.t_s = t_s
        self.measurements += 1

    def at(self, t_s: float) -> Vec3:
        """The target predicted to ``t_s``."""
        dt = max(0.0, t_s - self.t_s)
        (px, py, pz), (vx, vy, vz) = self.position_m, self.velocity_mps
        return (px + vx * dt, py + vy * dt, pz + vz * dt)

    def age_s(self, t_s: float) -> float:
        return t_s - self.t_s


class PrecisionLanding:
    """The precision-land state machine of one vehicle."""

    def __init__(self) -> None:
        self.target = LandingTargetEstimator()
        self.mode = OPPORTUNISTIC
        self.state = PrecLandState.HORIZONTAL_APPROACH
        self.searches = 0
        self._search_until_s = 0.0

    def start(self, mode: int) -> None:
        self.mode = REQUIRED if mode == REQUIRED else OPPORTUNISTIC
        self.state = PrecLandState.HORIZONTAL_APPROACH
        self.searches = 0

    def update(
        self,
        params: Px4Params,
        t_s: float,
        position_m: Vec3,
        height_above_ground_m: float,
        sp: TrajectorySetpoint,
        land_speed_mps: float,
    ) -> None:
        """Steer ``sp`` for this step (world frame, PX4's estimated one)."""
        p = params
        x, y, z = position_m
        seen = self.target.measurements > 0 and self.target.age_s(t_s) <= p.pld_btout_s
        state = self.state
        if state in (PrecLandState.HORIZONTAL_APPROACH, PrecLandState.DESCEND_ABOVE_TARGET):
            if not seen:
                state = self._lost(p, t_s)
        elif state is PrecLandState.SEARCH:
            if seen:
                state = PrecLandState.HORIZONTAL_APPROACH
            elif t_s >= self._search_until_s:
                state = self._lost(p, t_s)
        if state in (PrecLandState.HORIZONTAL_APPROACH, PrecLandState.DESCEND_ABOVE_TARGET):
            tx, ty, _ = self.target.at(t_s)
            vx, vy, _ = self.target.velocity_mps
            close = math.hypot(tx - x, ty - y) <= p.pld_hacc_rad_m
            if state is PrecLandState.HORIZONTAL_APPROACH and close:
                state = PrecLandState.DESCEND_ABOVE_TARGET
            elif state is PrecLandState.DESCEND_ABOVE_TARGET and (
                math.hypot(tx - x, ty - y) > 2.0 * p.pld_hacc_rad_m
            ):
                state = PrecLandState.HORIZONTAL_APPROACH
            if state is PrecLandState.DESCEND_ABOVE_TARGET and (
                height_above_ground_m <= p.pld_fappr_alt_m
            ):
                state = PrecLandState.FINAL_APPROACH
            sp.x_m, sp.y_m, sp.vx_mps, sp.vy_mps = tx, ty, vx, vy
            if state is PrecLandState.HORIZONTAL_APPROACH:
                if sp.z_m != sp.z_m:
                    sp.z_m = z
                sp.vz_mps = NAN
            else:
                sp.z_m, sp.vz_mps = NAN, -land_speed_mps
        if state is PrecLandState.FINAL_APPROACH:
            vx, vy, _ = self.target.velocity_mps
            sp.x_m = sp.y_m = sp.z_m = NAN
            sp.vx_mps, sp.vy_mps, sp.vz_mps = vx, vy, -land_speed_mps
        if state is PrecLandState.SEARCH:
            sp.x_m, sp.y_m, sp.z_m = (
                x if sp.x_m != sp.x_m else sp.x_m,
                y if sp.y_m != sp.y_m else sp.y_m,
                p.pld_srch_alt_m,
            )
            sp.vx_mps = sp.vy_mps = sp.vz_mps = NAN
        if state is PrecLandState.FALLBACK:  # PX4 lands normally where it is
            if sp.x_m != sp.x_m:
                sp.x_m, sp.y_m = x, y
            sp.vx_mps = sp.vy_mps = NAN
            sp.z_m, sp.vz_mps = NAN, -land_speed_mps
        self.state = state

    def _lost(self, params: Px4Params, t_s: float) -> PrecLandState:
        if self.mode == REQUIRED and self.searches < params.pld_max_srch:
            self.searches += 1
            self._search_until_s = t_s + params.pld_srch_tout_s
            return PrecLandState.SEARCH
        return PrecLandState.FALLBACK
