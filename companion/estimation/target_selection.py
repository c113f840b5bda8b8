"""Which red blob is the pad: the one of the pad's size, nearest where the filter expects it.

The paper takes the largest red contour. In a field with red cars, roofs and
signs about (SPEC §5.6) the largest is often not the pad, so the detector
hands over every blob that passes its shape rules and the estimator, which
knows the geometry, decides:

1. **Size**: the pad's disc has a known diameter. A blob's area in pixels,
   mapped through the ground homography's Jacobian (and the lens's
   undistortion), is the ground area it would cover on the pad's plane; the
   pad's is π(D/2)². A car's roof, a shed, a sign seen from 10 m cover
   several times that (and they stand above the pad's plane, which only makes
   them look larger): anything off by more than ``max_area_ratio`` either way
   is not the pad. The bound is wide because the UAV's own height — which
   scales the ground area with its square — may still carry the barometer's
   bias (``height_bias`` measures it from the very same ratio).
2. **Consistency**: with the filter running, the blob nearest its prediction
   (Mahalanobis) wins; the filter's gate then decides whether it is near
   enough. Without a filter, the blob whose size is nearest the pad's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.estimation.camera_geometry import CameraIntrinsics


@dataclass(frozen=True)
class SizeGate:
    """The pad disc's diameter, how far off a blob's size may be, and the detector's edge.

    ``mask_edge_px``: the red mask's outline lies this far outside the disc's
    true edge (the Cr threshold keeps pixels a third covered by red, and
    anti-aliasing spreads the edge), so a blob of radius R looks (R + e)²/R²
    too large — 25 % at 6 px, measured on rendered frames as 1 + 1.4/R.
    """

    pad_diameter_m: float = 0.5
    max_area_ratio: float = 2.5
    mask_edge_px: float = 0.7

    @property
    def pad_area_m2(self) -> float:
        return math.pi * (0.5 * self.pad_diameter_m) ** 2

    def disc_area_px(self, blob_area_px: float) -> float:
        """The disc's own area in pixels, from its blob's (less the mask's outer rim)."""
        radius = max(0.0, math.sqrt(blob_area_px / math.pi) - self.mask_edge_px)
        return math.pi * radius * radius

    def accepts(self, area_ratio: float) -> bool:
        return 1.0 / self.max_area_ratio <= area_ratio <= self.max_area_ratio


def undistortion_area_scale(intrinsics: CameraIntrinsics, u_px: float, v_px: float) -> float:
    """|det ∂(pinhole pixel)/∂(lens pixel)| at (u, v): how the lens squeezed areas there."""
    if not intrinsics.distorted:
        return 1.0
    u0, v0 = intrinsics.undistort(u_px, v_px)
    u1, v1 = intrinsics.undistort(u_px + 1.0, v_px)
    u2, v2 = intrinsics.undistort(u_px, v_px + 1.0)
    return abs((u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0))


def undistort_detection(
    intrinsics: CameraIntrinsics,
    pixel_xy: tuple[float, float],
    outline_px: np.ndarray | None,
    with_area_scale: bool,
) -> tuple[tuple[float, float], float, np.ndarray | None]:
    """A blob's centroid and outline undistorted, and the lens's area scale at the centroid.

    What ``intrinsics.undistort`` of the centroid, ``undistortion_area_scale``
    and ``undistort_points`` of the outline give, in one OpenCV call: it
    iterates each point on its own, so together they come out the same to the
    bit, and the field's estimator paid for five calls a blob.
    """
    if not intrinsics.distorted:
        return pixel_xy, 1.0, outline_px
    u, v = pixel_xy
    points = [[u, v], [u + 1.0, v], [u, v + 1.0]] if with_area_scale else [[u, v]]
    if outline_px is not None:
        points.extend(outline_px.tolist())
    out = intrinsics.undistort_points(np.array(points, dtype=np.float64))
    (u0, v0), rest = out[0].tolist(), out[1:]
    scale = 1.0
    if with_area_scale:
        (u1, v1), (u2, v2) = rest[:2].tolist()
        scale = abs((u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0))
        rest = rest[2:]
    return (u0, v0), scale, None if outline_px is None else rest


def ground_area_m2(area_px: float, jacobian_m_per_px: np.ndarray, lens_scale: float) -> float:
    """The ground area a blob of ``area_px`` (lens pixels) covers on the pad's plane."""
    (a, b), (c, d) = jacobian_m_per_px.tolist()
    return area_px * lens_scale * abs(a * d - b * c)


def log_size_error(area_ratio: float) -> float:
    """How far a blob's size is from the pad's, symmetric in over- and under-size."""
    return abs(math.log(area_ratio)) if area_ratio > 0.0 else math.inf
