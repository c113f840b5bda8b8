"""The rover's exact motion at any time: ground truth for the emulator and the tests.

Two layers, each with one job:

- **Path geometry**, parameterised by arc length (``rover_link.route_geometry``,
  shared with the rover daemon, which computes its landing window on the same
  paths): a scenario's ``[rover] path`` becomes one here (``build_path``).
  Waypoint coordinates are world coordinates; the suite's files start at [0, 0].
- **Speed along the path**, in time: a constant speed or a piecewise-linear
  profile, integrated exactly (piecewise quadratic distance).

``RoverMotion`` joins them into ``RoverState`` messages: velocity v·T,
acceleration a·T + v²κ·N (T the tangent, N the left normal), yaw rate v·κ.
Every evaluation is O(log n) table look-ups plus closed-form trig, so it is
cheap enough to call at every physics step for a whole run.

Time starts at 0: negative times are refused. Speeds must be ≥ 0. When
``speed_profile`` is given it is used and ``speed_mps`` ignored.
"""

from __future__ import annotations

import bisect
import math
from typing import NamedTuple

from emulator.scenario import (
    PathSpec,
    RoverSpec,
    SinePath,
    StaircasePath,
    StraightPath,
    Vec2,
    WaypointPath,
)
from rover_link.messages import RoverState
from rover_link.route_geometry import (
    ChainThenStraight,
    PathGeometry,
    PathSample,
    RepeatingChain,
    Segment,
    SegmentChain,
    SineCurve,
    looped_waypoint_path,
    open_waypoint_path,
    staircase_path,
    straight_path,
)

__all__ = [
    "ChainThenStraight",
    "PathGeometry",
    "PathSample",
    "RepeatingChain",
    "RoverMotion",
    "Segment",
    "SegmentChain",
    "SineCurve",
    "SpeedProfile",
    "SpeedSample",
    "build_path",
    "looped_waypoint_path",
    "open_waypoint_path",
    "staircase_path",
    "straight_path",
]


def build_path(spec: PathSpec) -> PathGeometry:
    """The geometry for a scenario path."""
    if isinstance(spec, StraightPath):
        return straight_path(math.radians(spec.heading_deg))
    if isinstance(spec, WaypointPath):
        if spec.loop:
            return looped_waypoint_path(spec.points, spec.corner_radius_m)
        return open_waypoint_path(spec.points, spec.corner_radius_m)
    if isinstance(spec, SinePath):
        if spec.amplitude_m == 0.0:
            return straight_path(math.radians(spec.heading_deg))
        return SineCurve(spec.amplitude_m, spec.wavelength_m, math.radians(spec.heading_deg))
    if isinstance(spec, StaircasePath):
        return staircase_path(
            spec.step_length_m,
            spec.step_width_m,
            math.radians(spec.heading_deg),
            spec.corner_radius_m,
        )
    raise TypeError(f"unknown path spec {type(spec).__name__}")


# ------------------------------------------------------------------------------ speed


class SpeedSample(NamedTuple):
    """Distance travelled, speed and tangential acceleration at one time."""

    distance_m: float
    speed_mps: float
    accel_mps2: float


class SpeedProfile:
    """Speed piecewise linear in time between knots, held before the first and after the last.

    Distance is the exact integral from t = 0 (piecewise quadratic), so the
    rover's position, velocity and acceleration are mutually consistent.
    """

    def __init__(self, knots: tuple[Vec2, ...]) -> None:
        if not knots:
            raise ValueError("speed_profile needs at least one (t_s, v_mps) point")
        self._t = [float(t) for t, _ in knots]
        self._v = [float(v) for _, v in knots]
        if any(not math.isfinite(v) or v < 0.0 for v in self._v):
            raise ValueError(f"speeds must be finite and >= 0, got {self._v}")
        if any(b <= a for a, b in zip(self._t, self._t[1:], strict=False)):
            raise ValueError(f"speed_profile times must increase strictly, got {self._t}")
        self._slope = [
            (v1 - v0) / (t1 - t0)
            for t0, t1, v0, v1 in zip(self._t, self._t[1:], self._v, self._v[1:], strict=False)
        ]
        area = [0.0]  # antiderivative at each knot, zero at the first
        for i, slope in enumerate(self._slope):
            dt = self._t[i + 1] - self._t[i]
            area.append(area[-1] + dt * (self._v[i] + 0.5 * slope * dt))
        self._area = area
        self._area_at_zero = self._antiderivative(0.0).distance_m

    @classmethod
    def constant(cls, speed_mps: float) -> SpeedProfile:
        return cls(((0.0, speed_mps),))

    @classmethod
    def from_spec(cls, spec: RoverSpec) -> SpeedProfile:
        """The profile if the scenario gives one, else its constant speed."""
        if spec.speed_profile is not None:
            return cls(spec.speed_profile)
        if spec.speed_mps is None:
            raise ValueError("rover needs speed_mps or speed_profile")
        return cls.constant(spec.speed_mps)

    def _antiderivative(self, t_s: float) -> SpeedSample:
        """∫ v from the first knot (negative before it), with v and slope; right-continuous."""
        ts, vs = self._t, self._v
        if t_s < ts[0]:
            return SpeedSample(vs[0] * (t_s - ts[0]), vs[0], 0.0)
        if t_s >= ts[-1]:
            return SpeedSample(self._area[-1] + vs[-1] * (t_s - ts[-1]), vs[-1], 0.0)
        i = bisect.bisect_right(ts, t_s) - 1
        dt = t_s - ts[i]
        slope = self._slope[i]
        return SpeedSample(
            self._area[i] + dt * (vs[i] + 0.5 * slope * dt), vs[i] + slope * dt, slope
        )

    def at(self, t_s: float) -> SpeedSample:
        """Distance since t = 0, speed and tangential acceleration at ``t_s`` (≥ 0)."""
        if not t_s >= 0.0:
            raise ValueError(f"time must be >= 0, got {t_s}")
        raw = self._antiderivative(t_s)
        return SpeedSample(
            max(0.0, raw.distance_m - self._area_at_zero), raw.speed_mps, raw.accel_mps2
        )


# ------------------------------------------------------------------------------ rover


class RoverMotion:
    """The rover of one scenario: its exact state at any time t ≥ 0."""

    def __init__(self, spec: RoverSpec) -> None:
        self.spec = spec
        self.path: PathGeometry = build_path(spec.path)
        self.speed = SpeedProfile.from_spec(spec)
        self._z_m = spec.pad_height_m

    def distance_at(self, t_s: float) -> float:
        """Arc length travelled along the path since t = 0."""
        return self.speed.at(t_s).distance_m

    def state_at(self, t_s: float) -> RoverState:
        """Pad position (top surface), velocity, acceleration, heading and yaw rate at ``t_s``."""
        s, v, a = self.speed.at(t_s)
        p = self.path.sample(s)
        cos_h, sin_h = math.cos(p.heading_rad), math.sin(p.heading_rad)
        a_normal = v * v * p.curvature_1pm
        return RoverState(
            t_s=t_s,
            position_m=(p.x_m, p.y_m, self._z_m),
            velocity_mps=(v * cos_h, v * sin_h, 0.0),
            acceleration_mps2=(a * cos_h - a_normal * sin_h, a * sin_h + a_normal * cos_h, 0.0),
            heading_rad=p.heading_rad,
            yaw_rate_radps=v * p.curvature_1pm,
        )
