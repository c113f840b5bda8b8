"""When is it safe to land? Decided by the rover from its own motion (paper §VI.A).

"straight-only": safe on approximately straight stretches, unsafe during turns
and hard acceleration. Hysteresis: unsafe the moment a bound is exceeded, safe
again only after the motion has stayed within bounds for ``settle_s`` — a UAV
committed to a descent should not see the flag flicker at the end of a turn.

"route" (issue 15.4): the rover knows its route, so it need not wait for a turn
to tell it is turning: safe while the straight road left ahead
(``rover_link.landing_window``) lasts at least ``min_window_s``, unsafe ahead
of a corner. ``min_window_s`` is the least any landing's last metre takes; the
UAV, which knows its own height, decides from the window itself whether its
descent fits (``companion.landing.automaton``). Without a window (no route
configured) it cannot promise any stretch, and falls back to "straight-only".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rover_link.messages import LandingWindow, RoverState

LANDING_POLICIES = ("always", "straight-only", "route")


@dataclass(frozen=True)
class SafetyThresholds:
    policy: str = "always"
    max_yaw_rate_dps: float = 3.0
    max_accel_mps2: float = 0.5
    settle_s: float = 1.0
    headings_deg: tuple[float, ...] | None = None
    heading_tolerance_deg: float = 10.0
    min_window_s: float = 1.5


def _heading_allowed(heading_rad: float, thresholds: SafetyThresholds) -> bool:
    if thresholds.headings_deg is None:
        return True
    heading_deg = math.degrees(heading_rad)
    for allowed in thresholds.headings_deg:
        diff = (heading_deg - allowed + 180.0) % 360.0 - 180.0
        if abs(diff) <= thresholds.heading_tolerance_deg:
            return True
    return False


def motion_within_bounds(state: RoverState, thresholds: SafetyThresholds) -> bool:
    """Is this instant of motion 'approximately straight' (no hysteresis)?"""
    accel = math.hypot(state.acceleration_mps2[0], state.acceleration_mps2[1])
    return (
        abs(math.degrees(state.yaw_rate_radps)) <= thresholds.max_yaw_rate_dps
        and accel <= thresholds.max_accel_mps2
        and _heading_allowed(state.heading_rad, thresholds)
    )


class LandingSafetyPolicy:
    """Turns a stream of RoverState into the landing flag's 'safe' bit."""

    def __init__(self, thresholds: SafetyThresholds) -> None:
        if thresholds.policy not in LANDING_POLICIES:
            raise ValueError(f"unknown landing policy {thresholds.policy!r}")
        self.thresholds = thresholds
        self._within_since_s: float | None = None

    def update(self, state: RoverState, window: LandingWindow | None = None) -> bool:
        """Safe now? ``window`` is the route's look ahead, where the rover knows its route."""
        if self.thresholds.policy == "always":
            return True
        if self.thresholds.policy == "route" and window is not None:
            self._within_since_s = None
            return window.straight_left_s >= self.thresholds.min_window_s
        if not motion_within_bounds(state, self.thresholds):
            self._within_since_s = None
            return False
        if self._within_since_s is None:
            self._within_since_s = state.t_s
        return state.t_s - self._within_since_s >= self.thresholds.settle_s
