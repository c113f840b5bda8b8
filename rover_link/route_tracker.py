"""Where the rover is on its own route, and the landing window that leaves ahead of it.

The emulator knows its rover's arc length exactly; a field rover knows its
route (the waypoints it was sent, ``[route]`` of the daemon's config) and its
own position estimate, in the same local frame. The tracker finds the arc
length by projecting each position onto the route, searching only a stretch
around the last one (``search_back_m`` behind, ``search_ahead_m`` ahead), so a
route that crosses itself is not confused and the cost stays a few hundred
path evaluations a state. The first fix, or one after the rover left its
route, searches the route's first ``initial_search_m`` whole. A rover farther
than ``max_off_route_m`` from its route is not on it: the window is unknown
(None), and the UAVs land as they would without a route.

A position estimate off by a metre (GNSS) moves the window by a metre, a fifth
of a second at 5 m/s: inside the UAV's start margin (``window_start_margin_s``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rover_link.landing_window import StraightBounds, landing_window
from rover_link.messages import LandingWindow, RoverState
from rover_link.route_geometry import PathGeometry


@dataclass(frozen=True)
class TrackerSettings:
    max_off_route_m: float = 5.0
    search_back_m: float = 5.0
    search_ahead_m: float = 30.0
    step_m: float = 0.25
    initial_search_m: float = 2000.0
    initial_step_m: float = 1.0


class RouteTracker:
    def __init__(
        self,
        path: PathGeometry,
        bounds: StraightBounds,
        settings: TrackerSettings | None = None,
    ) -> None:
        self.path = path
        self.bounds = bounds
        self.settings = settings or TrackerSettings()
        self.s_m: float | None = None
        self.off_route_m = math.inf

    def _nearest(self, x: float, y: float, start: float, stop: float, step: float) -> float:
        best_s, best_d = start, math.inf
        s = start
        while s <= stop:
            p = self.path.sample(s)
            d = math.hypot(p.x_m - x, p.y_m - y)
            if d < best_d:
                best_s, best_d = s, d
            s += step
        self.off_route_m = best_d
        return best_s

    def locate(self, x_m: float, y_m: float) -> float | None:
        """The rover's arc length on its route, or None while it is off it."""
        cfg = self.settings
        if self.s_m is None:
            coarse = self._nearest(x_m, y_m, 0.0, cfg.initial_search_m, cfg.initial_step_m)
            low = max(0.0, coarse - cfg.initial_step_m)
            s = self._nearest(x_m, y_m, low, coarse + cfg.initial_step_m, cfg.step_m)
        else:
            low = max(0.0, self.s_m - cfg.search_back_m)
            s = self._nearest(x_m, y_m, low, self.s_m + cfg.search_ahead_m, cfg.step_m)
        self.s_m = s if self.off_route_m <= cfg.max_off_route_m else None
        return self.s_m

    def window(self, state: RoverState) -> LandingWindow | None:
        """The landing window ahead of this state, or None (unknown) off the route."""
        s = self.locate(state.position_m[0], state.position_m[1])
        if s is None:
            return None
        speed = math.hypot(state.velocity_mps[0], state.velocity_mps[1])
        return landing_window(self.path.curvature, s, speed, self.bounds)
