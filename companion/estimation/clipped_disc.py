"""The pad's centre from the part of its disc still in the frame.

The camera looks forward, pitched down 45° (the paper's mount), so the lowest
ray in view is 8° short of straight down: a UAV over the pad's centre sees the
ground from 0.14 × its height ahead of it on. The 0.5 m disc is then cut by the
frame's bottom edge from about 1 m up, and the detector rightly refuses a cut
blob as a whole disc (its centroid is the visible part's). Until this, vision
ended there: the last metre was flown on a prediction, 0.1–0.2 m of drift in the
field profile, and a fix older than ``lost_in_land_s`` aborted the descent
(Fig. 6c, field).

But the cut disc's remaining edge is still the disc's edge. Mapped to the
pad's plane through the ground homography it is an arc of a circle whose
radius is known, and a circle of known radius is fixed by an arc of 90° or
more. So: map, fit (Kåsa's algebraic fit; its radius over the disc's is the
height's error, undone; then Gauss–Newton with the radius held), and accept
only what looks like the disc — the free fit's radius near the disc's, the
points on the circle to a couple of centimetres, enough arc.
Whatever passes still has to pass the filter's gate, and a clipped blob never
starts a track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ClippedDiscRules:
    """When an arc is the pad's disc: what the fit must show."""

    min_arc_deg: float = 100.0
    min_height_m: float = 0.2
    """Below this the camera sees the disc edge-on from centimetres up: a centimetre of
    height error is a tenth of the scale, and a fix 0.3 m off put a UAV on the rover's
    body (Fig. 6d, field). The last decimetres are the prediction's."""
    radius_tolerance: float = 0.3
    """The free fit's radius within ±30 % of the disc's (the mask's edge, the lens)."""
    max_rms_m: float = 0.02
    extra_std_m: float = 0.03
    """Added to the fix's spread: the arc's fit is less sure than a whole disc's outline."""
    radius_relative_std: float = 0.05
    """How well the free fit's radius measures the height (``height_bias``): lengths on
    the pad's plane scale with the height the homography assumed."""


@dataclass(frozen=True)
class ArcFit:
    centre_xy: tuple[float, float]
    free_radius_m: float
    rms_m: float
    arc_deg: float


def _kasa(points: np.ndarray) -> tuple[float, float, float] | None:
    """Algebraic circle fit: x² + y² + Dx + Ey + F = 0 in least squares."""
    a = np.column_stack([points[:, 0], points[:, 1], np.ones(len(points))])
    b = -(points[:, 0] ** 2 + points[:, 1] ** 2)
    (d, e, f), *_ = np.linalg.lstsq(a, b, rcond=None)
    r2 = 0.25 * (d * d + e * e) - f
    if not math.isfinite(r2) or r2 <= 0.0:
        return None
    return -0.5 * d, -0.5 * e, math.sqrt(r2)


def _arc_deg(points: np.ndarray, centre: np.ndarray) -> float:
    """How much of the circle the points cover: 360° less the largest gap between them."""
    angles = np.sort(np.arctan2(points[:, 1] - centre[1], points[:, 0] - centre[0]))
    gaps = np.diff(np.concatenate([angles, angles[:1] + 2.0 * math.pi]))
    return math.degrees(2.0 * math.pi - float(gaps.max()))


def fit_known_circle(points_xy: np.ndarray, radius_m: float, iterations: int = 8) -> ArcFit | None:
    """The centre of the circle of ``radius_m`` through ground points (N×2, offsets from the
    point below the camera), the points first rescaled by the free fit; None if degenerate."""
    if len(points_xy) < 5:
        return None
    free = _kasa(points_xy)
    if free is None:
        return None
    # Ground offsets under the homography scale with the height it assumed: a free radius
    # k × the disc's says the height is off by k, and so is every point. Undone before the
    # radius is held, or a baro reading 25 % high leaves no circle of the disc's size fitting.
    scale = free[2] / radius_m
    points_xy = points_xy / scale
    centre = np.array(free[:2]) / scale
    for _ in range(iterations):
        d = points_xy - centre
        dist = np.hypot(d[:, 0], d[:, 1])
        if np.any(dist < 1e-9):
            return None
        residual = dist - radius_m
        jac = -d / dist[:, None]  # ∂dist/∂centre
        step, *_ = np.linalg.lstsq(jac, -residual, rcond=None)
        centre = centre + step
        if float(np.hypot(*step)) < 1e-6:
            break
    d = points_xy - centre
    rms = float(np.sqrt(np.mean((np.hypot(d[:, 0], d[:, 1]) - radius_m) ** 2)))
    return ArcFit((float(centre[0]), float(centre[1])), free[2], rms, _arc_deg(points_xy, centre))


def accepts(fit: ArcFit, radius_m: float, rules: ClippedDiscRules) -> bool:
    return (
        fit.arc_deg >= rules.min_arc_deg
        and abs(fit.free_radius_m / radius_m - 1.0) <= rules.radius_tolerance
        and fit.rms_m <= rules.max_rms_m
    )
