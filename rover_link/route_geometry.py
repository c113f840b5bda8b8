"""The rover's route as geometry, by arc length: shared by the emulator and the rover daemon.

The emulator drives its rover along these paths (``emulator.rover_motion``); a
rover that knows its route computes its landing window on them
(``rover_link.landing_window``, ``rover_link.route_tracker``). Pure math: no
clock, no I/O, nothing of the emulator (the vehicle packages never import it).

Parameterised by arc length ``s`` ≥ 0: where the pad is (``point``), which way
it travels (``heading``, CCW from world x, unwrapped so it never jumps by 2π)
and how sharply it turns (``curvature``, 1/m, positive to the left). Straight
legs and circular arcs are evaluated in closed form; the sine path integrates
its arc length once (Gauss–Legendre) and inverts it with Newton's method.

Decisions fixed here (relied on by tests):

- Waypoint coordinates are the route's frame; the path starts at ``points[0]``
  as given. Straight, sine and staircase paths start at the origin.
- Corners are circular arcs tangent to both legs. A corner's radius is clipped
  so that its tangent length (r·tan(|turn|/2)) takes at most half of each
  adjacent leg; the staircase's first leg follows the same rule.
- ``corner_radius_m`` must be > 0: a sharp corner would need an infinite yaw
  rate, so 0 is refused with ``ValueError``. So is a leg that turns straight
  back on itself (a 180° corner has no tangent arc).
- A looped waypoint path starts where the first leg's straight part begins,
  just after the rounded corner at ``points[0]``, with the first leg's heading;
  it repeats forever and its heading grows by 2π (times the polygon's turning
  number) per lap.
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

Vec2 = tuple[float, float]

TWO_PI = 2.0 * math.pi
_MIN_LEG_M = 1e-9  # consecutive waypoints closer than this are the same point
_COLLINEAR_RAD = 1e-12  # a corner turning less than this needs no arc
_REVERSAL_RAD = 1e-9  # a corner within this of 180° has no tangent arc


class PathSample(NamedTuple):
    """The path's geometry at one arc length, computed together for one look-up."""

    x_m: float
    y_m: float
    heading_rad: float
    curvature_1pm: float


# --------------------------------------------------------------------------- geometry


class PathGeometry(ABC):
    """A path parameterised by arc length; subclasses implement ``_sample``."""

    def sample(self, s_m: float) -> PathSample:
        """Point, heading and curvature at arc length ``s_m`` (≥ 0)."""
        if not s_m >= 0.0:
            raise ValueError(f"arc length must be >= 0, got {s_m}")
        return self._sample(s_m)

    def point(self, s_m: float) -> Vec2:
        """World (x, y) of the path at arc length ``s_m``."""
        p = self.sample(s_m)
        return (p.x_m, p.y_m)

    def heading(self, s_m: float) -> float:
        """Direction of travel at ``s_m``, rad CCW from world x, unwrapped."""
        return self.sample(s_m).heading_rad

    def curvature(self, s_m: float) -> float:
        """Signed curvature at ``s_m``, 1/m, positive when turning left."""
        return self.sample(s_m).curvature_1pm

    @abstractmethod
    def _sample(self, s_m: float) -> PathSample: ...


class Segment:
    """A straight piece (curvature 0) or a circular arc, in closed form.

    ``length_m`` may be ``math.inf`` for a line that goes on forever.
    """

    __slots__ = ("_cos", "_sin", "curvature_1pm", "heading_rad", "length_m", "x_m", "y_m")

    def __init__(
        self, x_m: float, y_m: float, heading_rad: float, curvature_1pm: float, length_m: float
    ) -> None:
        self.x_m = x_m
        self.y_m = y_m
        self.heading_rad = heading_rad
        self.curvature_1pm = curvature_1pm
        self.length_m = length_m
        self._cos = math.cos(heading_rad)
        self._sin = math.sin(heading_rad)

    def sample(self, ds_m: float) -> PathSample:
        """Geometry ``ds_m`` along the segment from its start."""
        k = self.curvature_1pm
        if k == 0.0:
            return PathSample(
                self.x_m + ds_m * self._cos, self.y_m + ds_m * self._sin, self.heading_rad, 0.0
            )
        # Chord form 2·sin(κds/2)/κ along the mid heading: no cancellation for small κ·ds.
        half_turn = 0.5 * k * ds_m
        chord = 2.0 * math.sin(half_turn) / k
        mid = self.heading_rad + half_turn
        return PathSample(
            self.x_m + chord * math.cos(mid),
            self.y_m + chord * math.sin(mid),
            self.heading_rad + 2.0 * half_turn,
            k,
        )


class SegmentChain:
    """Finitely many segments end to end, located by bisection on their start s."""

    def __init__(self, segments: list[Segment]) -> None:
        self.segments = tuple(seg for seg in segments if seg.length_m > 0.0)
        starts = [0.0]
        for seg in self.segments:
            starts.append(starts[-1] + seg.length_m)
        self.length_m = starts[-1]
        self._starts = starts[:-1]

    def sample(self, s_m: float) -> PathSample:
        """Geometry at ``s_m`` in [0, length]; values just outside extend the end segments."""
        i = bisect.bisect_right(self._starts, s_m) - 1
        i = min(max(i, 0), len(self.segments) - 1)
        return self.segments[i].sample(s_m - self._starts[i])


class ChainThenStraight(PathGeometry):
    """A finite chain, then a straight line forever: open waypoint paths and straight lines."""

    def __init__(self, chain: SegmentChain, tail: Segment) -> None:
        self.chain = chain
        self.tail = tail

    def _sample(self, s_m: float) -> PathSample:
        if s_m < self.chain.length_m:
            return self.chain.sample(s_m)
        return self.tail.sample(s_m - self.chain.length_m)


class RepeatingChain(PathGeometry):
    """A lead-in chain, then one lap repeated forever: looped waypoints and staircases.

    Each lap is the previous one shifted by ``shift_m`` with ``turn_rad`` added
    to the heading (a multiple of 2π, so the shape itself is not rotated).
    Working modulo the lap keeps the evaluation exact however far the rover goes.
    """

    def __init__(
        self, lead_in: SegmentChain, lap: SegmentChain, shift_m: Vec2, turn_rad: float
    ) -> None:
        if lap.length_m <= 0.0:
            raise ValueError("a repeating path needs a lap of positive length")
        self.lead_in = lead_in
        self.lap = lap
        self.lead_in_length_m = lead_in.length_m
        self.lap_length_m = lap.length_m
        self.shift_m = shift_m
        self.turn_rad = turn_rad

    def _sample(self, s_m: float) -> PathSample:
        if s_m < self.lead_in_length_m:
            return self.lead_in.sample(s_m)
        laps, rest = divmod(s_m - self.lead_in_length_m, self.lap_length_m)
        p = self.lap.sample(rest)
        return PathSample(
            p.x_m + laps * self.shift_m[0],
            p.y_m + laps * self.shift_m[1],
            p.heading_rad + laps * self.turn_rad,
            p.curvature_1pm,
        )


class _GaussLegendre:
    """Fixed-order Gauss–Legendre rule on [a, b]: exact to ~1e-16 for smooth integrands."""

    def __init__(self, order: int) -> None:
        nodes, weights = np.polynomial.legendre.leggauss(order)
        self._nodes = [0.5 * (float(n) + 1.0) for n in nodes]
        self._weights = [0.5 * float(w) for w in weights]

    def integrate_speed(self, a: float, b: float, k: float, c: float) -> float:
        """∫ₐᵇ √(1 + (c·cos kx)²) dx, the arc length element of y = (c/k)·sin kx."""
        width = b - a
        total = 0.0
        for node, weight in zip(self._nodes, self._weights, strict=True):
            total += weight * math.hypot(1.0, c * math.cos(k * (a + width * node)))
        return total * width


_GAUSS_LEGENDRE_12 = _GaussLegendre(12)


class SineCurve(PathGeometry):
    """y' = A·sin(2πx'/λ) for x' ≥ 0 in a frame turned by the heading.

    The arc length of one wavelength is integrated once on a table of
    sub-intervals; any arc length is then whole wavelengths plus a remainder,
    and the remainder is inverted to x' by Newton's method started from the
    table. Trig uses the remainder phase only, so precision does not decay
    with distance.
    """

    _NEWTON_STEP_TOL_M = 1e-13
    _NEWTON_MAX_ITER = 12

    def __init__(self, amplitude_m: float, wavelength_m: float, heading_rad: float) -> None:
        if not wavelength_m > 0.0:
            raise ValueError(f"sine wavelength_m must be > 0, got {wavelength_m}")
        self.amplitude_m = amplitude_m
        self.wavelength_m = wavelength_m
        self.heading_rad = heading_rad
        self._cos = math.cos(heading_rad)
        self._sin = math.sin(heading_rad)
        self._k = TWO_PI / wavelength_m
        self._c = amplitude_m * self._k  # peak slope
        # Sub-intervals fine enough for the integrand's sharpest bend (width ~ 1/(c·k)).
        n_sub = 32 * max(1, math.ceil(abs(self._c)))
        self._dx = wavelength_m / n_sub
        arcs = [0.0]
        for j in range(n_sub):
            a = j * self._dx
            arcs.append(arcs[-1] + self._arc_between(a, a + self._dx))
        self._arc_nodes = arcs
        self.wavelength_arc_m = arcs[-1]

    def _arc_between(self, a: float, b: float) -> float:
        return _GAUSS_LEGENDRE_12.integrate_speed(a, b, self._k, self._c)

    def _arc_within_wavelength(self, x: float) -> float:
        """Arc length from x' = 0 to x in [0, λ]."""
        j = min(max(int(x / self._dx), 0), len(self._arc_nodes) - 2)
        return self._arc_nodes[j] + self._arc_between(j * self._dx, x)

    def _x_within_wavelength(self, arc_m: float) -> float:
        """The x' in [0, λ] whose arc length from 0 is ``arc_m``."""
        nodes = self._arc_nodes
        j = min(max(bisect.bisect_right(nodes, arc_m) - 1, 0), len(nodes) - 2)
        x = (j + (arc_m - nodes[j]) / (nodes[j + 1] - nodes[j])) * self._dx
        for _ in range(self._NEWTON_MAX_ITER):
            step = (self._arc_within_wavelength(x) - arc_m) / math.hypot(
                1.0, self._c * math.cos(self._k * x)
            )
            x = min(max(x - step, 0.0), self.wavelength_m)
            if abs(step) < self._NEWTON_STEP_TOL_M:
                break
        return x

    def x_at(self, s_m: float) -> float:
        """x' (along the heading) reached after arc length ``s_m``."""
        waves, rest = divmod(s_m, self.wavelength_arc_m)
        return waves * self.wavelength_m + self._x_within_wavelength(rest)

    def _sample(self, s_m: float) -> PathSample:
        waves, rest = divmod(s_m, self.wavelength_arc_m)
        x_rest = self._x_within_wavelength(rest)
        phase = self._k * x_rest
        slope = self._c * math.cos(phase)
        xf = waves * self.wavelength_m + x_rest
        yf = self.amplitude_m * math.sin(phase)
        curvature = -self._c * self._k * math.sin(phase) / (1.0 + slope * slope) ** 1.5
        return PathSample(
            xf * self._cos - yf * self._sin,
            xf * self._sin + yf * self._cos,
            self.heading_rad + math.atan(slope),
            curvature,
        )


# ------------------------------------------------------------------ building the paths


class _Corner(NamedTuple):
    """One rounded corner: how much of each leg it takes, how far it turns, its radius."""

    tangent_m: float
    turn_rad: float
    radius_m: float


_NO_CORNER = _Corner(0.0, 0.0, 0.0)


def _unit(frm: Vec2, to: Vec2) -> tuple[Vec2, float]:
    dx, dy = to[0] - frm[0], to[1] - frm[1]
    length = math.hypot(dx, dy)
    return (dx / length, dy / length), length


def _round_corner(
    u_in: Vec2, u_out: Vec2, leg_in_m: float, leg_out_m: float, radius_m: float
) -> _Corner:
    """The tangent arc between two legs, radius clipped to half of the shorter leg."""
    turn = math.atan2(
        u_in[0] * u_out[1] - u_in[1] * u_out[0], u_in[0] * u_out[0] + u_in[1] * u_out[1]
    )
    if abs(turn) < _COLLINEAR_RAD:
        return _Corner(0.0, turn, 0.0)
    if math.pi - abs(turn) < _REVERSAL_RAD:
        raise ValueError("waypoints turn straight back (180° corner): no tangent arc exists")
    tan_half = math.tan(0.5 * abs(turn))
    radius = min(radius_m, 0.5 * min(leg_in_m, leg_out_m) / tan_half)
    return _Corner(radius * tan_half, turn, radius)


def _arc_segment(corner_xy: Vec2, u_in: Vec2, heading_rad: float, corner: _Corner) -> Segment:
    x = corner_xy[0] - corner.tangent_m * u_in[0]
    y = corner_xy[1] - corner.tangent_m * u_in[1]
    curvature = math.copysign(1.0 / corner.radius_m, corner.turn_rad)
    return Segment(x, y, heading_rad, curvature, corner.radius_m * abs(corner.turn_rad))


def _legs_and_arcs(
    vertices: list[Vec2], corners: list[_Corner], closed: bool
) -> tuple[list[Segment], float]:
    """Segments along the legs between ``vertices``, with the arcs of ``corners``.

    ``corners[i]`` rounds vertex i. Open: legs 0..n-2, the end vertices have no
    corner. Closed: leg i runs to vertex (i+1) mod n, ending with the corner at
    vertex 0. Returns the segments and the total turn.
    """
    n = len(vertices)
    n_legs = n if closed else n - 1
    u0, _ = _unit(vertices[0], vertices[1])
    heading = math.atan2(u0[1], u0[0])
    segments: list[Segment] = []
    for i in range(n_legs):
        nxt = (i + 1) % n
        u, length = _unit(vertices[i], vertices[nxt])
        t_start, t_end = corners[i].tangent_m, corners[nxt].tangent_m
        start = (vertices[i][0] + t_start * u[0], vertices[i][1] + t_start * u[1])
        segments.append(Segment(start[0], start[1], heading, 0.0, length - t_start - t_end))
        corner = corners[nxt]
        if corner.radius_m > 0.0:
            segments.append(_arc_segment(vertices[nxt], u, heading, corner))
        heading += corner.turn_rad
    return segments, heading - math.atan2(u0[1], u0[0])


def _distinct_points(points: tuple[Vec2, ...], closed: bool) -> list[Vec2]:
    """Waypoints with repeats removed (including a closing repeat of the first point)."""
    kept: list[Vec2] = []
    for p in points:
        xy = (float(p[0]), float(p[1]))
        if not kept or math.hypot(xy[0] - kept[-1][0], xy[1] - kept[-1][1]) >= _MIN_LEG_M:
            kept.append(xy)
    if closed and len(kept) > 1:
        first, last = kept[0], kept[-1]
        if math.hypot(first[0] - last[0], first[1] - last[1]) < _MIN_LEG_M:
            kept.pop()
    return kept


def _require_positive_radius(radius_m: float) -> None:
    if not radius_m > 0.0:
        raise ValueError(
            f"corner_radius_m must be > 0 (a sharp corner needs an infinite yaw rate), "
            f"got {radius_m}"
        )


def _corners(vertices: list[Vec2], radius_m: float, closed: bool) -> list[_Corner]:
    n = len(vertices)
    corners = [_NO_CORNER] * n
    for i in range(n) if closed else range(1, n - 1):
        u_in, leg_in = _unit(vertices[i - 1], vertices[i])
        u_out, leg_out = _unit(vertices[i], vertices[(i + 1) % n])
        corners[i] = _round_corner(u_in, u_out, leg_in, leg_out, radius_m)
    return corners


def open_waypoint_path(points: tuple[Vec2, ...], radius_m: float) -> ChainThenStraight:
    """Rounded legs through ``points``, then straight on along the last leg forever."""
    _require_positive_radius(radius_m)
    vertices = _distinct_points(points, closed=False)
    if len(vertices) < 2:
        raise ValueError("a waypoint path needs at least two distinct points")
    corners = _corners(vertices, radius_m, closed=False)
    segments, turn = _legs_and_arcs(vertices, corners, closed=False)
    heading0 = math.atan2(vertices[1][1] - vertices[0][1], vertices[1][0] - vertices[0][0])
    end = vertices[-1]
    tail = Segment(end[0], end[1], heading0 + turn, 0.0, math.inf)
    return ChainThenStraight(SegmentChain(segments), tail)


def looped_waypoint_path(points: tuple[Vec2, ...], radius_m: float) -> RepeatingChain:
    """The closed polygon through ``points``, every corner rounded, repeated forever."""
    _require_positive_radius(radius_m)
    vertices = _distinct_points(points, closed=True)
    if len(vertices) < 3:
        raise ValueError("a looped waypoint path needs at least three distinct points")
    corners = _corners(vertices, radius_m, closed=True)
    segments, turn = _legs_and_arcs(vertices, corners, closed=True)
    lap_turn = TWO_PI * round(turn / TWO_PI)
    return RepeatingChain(SegmentChain([]), SegmentChain(segments), (0.0, 0.0), lap_turn)


def straight_path(heading_rad: float) -> ChainThenStraight:
    """A line from the origin along ``heading_rad``."""
    return ChainThenStraight(SegmentChain([]), Segment(0.0, 0.0, heading_rad, 0.0, math.inf))


def staircase_path(
    step_length_m: float, step_width_m: float, heading_rad: float, radius_m: float
) -> PathGeometry:
    """Steps of ``step_length_m`` along the heading and ``step_width_m`` to the left, forever.

    One lap runs from just after the first corner's straight part begins at
    (r, 0) to (L + r, W) in the heading frame; the first r metres are a lead-in.
    """
    _require_positive_radius(radius_m)
    if not step_length_m > 0.0:
        raise ValueError(f"staircase step_length_m must be > 0, got {step_length_m}")
    if step_width_m == 0.0:
        return straight_path(heading_rad)
    length, width = step_length_m, abs(step_width_m)
    side = math.copysign(1.0, step_width_m)
    r = min(radius_m, 0.5 * length, 0.5 * width)
    c, s = math.cos(heading_rad), math.sin(heading_rad)

    def world(x: float, y: float) -> Vec2:
        return (x * c - y * s, x * s + y * c)

    quarter = 0.5 * math.pi * side
    climb = heading_rad + quarter
    p1, p2, p3 = world(r, 0.0), world(length - r, 0.0), world(length, side * r)
    p4 = world(length, step_width_m - side * r)
    lap = [
        Segment(*p1, heading_rad, 0.0, length - 2.0 * r),
        Segment(*p2, heading_rad, side / r, 0.5 * math.pi * r),
        Segment(*p3, climb, 0.0, width - 2.0 * r),
        Segment(*p4, climb, -side / r, 0.5 * math.pi * r),
    ]
    lead_in = SegmentChain([Segment(0.0, 0.0, heading_rad, 0.0, r)])
    return RepeatingChain(lead_in, SegmentChain(lap), world(length, step_width_m), 0.0)
