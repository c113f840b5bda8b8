"""The landing window: how much straight road the rover has ahead, from its route.

A UAV that has to come down its last metre in about two seconds cannot do it
while the pad turns under it faster than its tilt can follow (the field
campaign's staircase corners at 5-6 m/s, 0.5-0.7 g: issue 15.4). The rover
knows its route, so it can say how long the road stays straight and when the
next straight stretch begins; the UAV then lands there instead.

"Straight" is where the rover's lateral acceleration v²|κ| and its yaw rate
v|κ| both stay within ``StraightBounds``: lateral acceleration is what the
UAV's tilt must match (at speed a gentle curve is already hard), yaw rate is
how fast the pad turns under a UAV holding the rover's heading (slowly, a
tight corner still is). The route is walked ahead in steps of ``step_m`` from
the rover's arc length, on any curvature function (``curvature_at``): the
emulator passes its path geometry, a field rover its configured route. The
route and the window are the rover's own knowledge; nothing here reads a
clock or a file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from rover_link.messages import LandingWindow

WINDOW_MAX_S = 600.0
"""The most the DBC's 16-bit, 0.01 s window signals carry (655 s), rounded down."""


@dataclass(frozen=True)
class StraightBounds:
    max_lateral_mps2: float = 3.5
    """About 0.36 g, bounded so that the campaign's sine (2 m / 40 m, 3.2 m/s² at 8 m/s),
    which the policy "always" lands at every speed, stays "straight" all along."""
    max_yaw_rate_dps: float = 25.0
    """The sine turns at 22 deg/s at 8 m/s; the staircase's 5 m corners at 23 deg/s at 2 m/s
    (landed by "always" every time) and at 34 deg/s from 3 m/s: corners from there on."""
    horizon_s: float = 30.0
    """How far ahead (at the current speed) the route is walked: a longer stretch is reported
    as this long, which is longer than any descent needs."""
    step_m: float = 0.5

    def __post_init__(self) -> None:
        if not (self.max_lateral_mps2 > 0 and self.max_yaw_rate_dps > 0):
            raise ValueError(f"straight bounds must be > 0: {self}")
        if not 0 < self.horizon_s <= WINDOW_MAX_S or not self.step_m > 0:
            raise ValueError(f"horizon_s must be in (0, {WINDOW_MAX_S:g}], step_m > 0: {self}")


def is_straight(curvature_1pm: float, speed_mps: float, bounds: StraightBounds) -> bool:
    """Is the road at this curvature, at this speed, straight enough to land on?"""
    k = abs(curvature_1pm)
    return (
        speed_mps * speed_mps * k <= bounds.max_lateral_mps2
        and math.degrees(speed_mps * k) <= bounds.max_yaw_rate_dps
    )


def landing_window(
    curvature_at: Callable[[float], float],
    s_m: float,
    speed_mps: float,
    bounds: StraightBounds,
) -> LandingWindow:
    """The window ahead of arc length ``s_m`` at ``speed_mps`` (see ``LandingWindow``).

    A rover standing still has all the time in the world: the whole horizon. The
    walk stops as soon as the next straight stretch has ended, so a route of
    short stretches costs a few dozen curvature evaluations per broadcast.
    """
    horizon = bounds.horizon_s
    if speed_mps <= 1e-3:
        return LandingWindow(horizon, horizon, horizon)
    horizon_m = horizon * speed_mps
    step = bounds.step_m

    def straight(ds_m: float) -> bool:
        return is_straight(curvature_at(s_m + ds_m), speed_mps, bounds)

    def run_end(ds_m: float, want: bool) -> float:
        """First distance at or after ``ds_m`` where straightness differs from ``want``."""
        while ds_m < horizon_m and straight(ds_m) == want:
            ds_m += step
        return min(ds_m, horizon_m)

    left_m = run_end(0.0, True)
    next_in_m = run_end(left_m, False)
    next_end_m = run_end(next_in_m, True)

    def seconds(distance_m: float) -> float:
        return min(horizon, distance_m / speed_mps)

    return LandingWindow(seconds(left_m), seconds(next_in_m), seconds(next_end_m - next_in_m))
