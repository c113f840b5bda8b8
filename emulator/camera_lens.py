"""Radial lens distortion of the emulated camera: where a real lens puts a pinhole's pixel.

OpenCV's (Brown–Conrady) radial model on normalised coordinates
x = (u − c_x)/f, y = (v − c_y)/f: x_d = x·(1 + k1·r² + k2·r⁴), r² = x² + y².
k1 < 0 is barrel distortion, the wide-angle Pi camera modules' kind. The
renderer projects with the pinhole and then moves each vertex with
``distort``; polygons with long edges are subdivided first (``densify``) so
their straight world edges come out curved as a lens draws them. The
inverse has no closed form: ``undistort`` uses OpenCV's iteration, the same
one a companion calls with its own calibration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

MAX_RADIUS = 2.0
"""Normalised radius (63° off axis) past which ``distort`` extrapolates linearly."""


@dataclass(frozen=True)
class LensDistortion:
    """Radial coefficients with the pinhole they apply to (focal length, principal point)."""

    k1: float
    k2: float
    focal_px: float
    cx_px: float
    cy_px: float

    @property
    def active(self) -> bool:
        return self.k1 != 0.0 or self.k2 != 0.0

    def distort(self, pixels: np.ndarray) -> np.ndarray:
        """Pinhole pixels (N, 2) → the pixels the lens images them at (a new array).

        Beyond ``MAX_RADIUS`` (normalised; the polynomial is meaningless far
        outside any lens's field) the radius grows linearly with the slope it
        has there, so a vertex far off-frame stays far off-frame, in order.
        """
        f = self.focal_px
        x = (pixels[:, 0] - self.cx_px) / f
        y = (pixels[:, 1] - self.cy_px) / f
        r2 = x * x + y * y
        scale = 1.0 + r2 * (self.k1 + self.k2 * r2)
        far = r2 > MAX_RADIUS * MAX_RADIUS
        if far.any():
            r = np.sqrt(r2[far])
            m, k1, k2 = MAX_RADIUS, self.k1, self.k2
            at_max = m * (1.0 + k1 * m * m + k2 * m**4)
            slope = 1.0 + 3.0 * k1 * m * m + 5.0 * k2 * m**4
            scale[far] = (at_max + slope * (r - m)) / r
        out = np.empty_like(pixels, dtype=float)
        out[:, 0] = x * scale * f + self.cx_px
        out[:, 1] = y * scale * f + self.cy_px
        return out

    def distort_xy(self, u_px: float, v_px: float) -> tuple[float, float]:
        """``distort`` of one pixel in Python floats, the same operations in the same order.

        The renderer's outlines are mostly four points, for which numpy's per-call
        cost was most of a frame's lens work; the result is the same to the bit.
        """
        f = self.focal_px
        x = (u_px - self.cx_px) / f
        y = (v_px - self.cy_px) / f
        r2 = x * x + y * y
        scale = 1.0 + r2 * (self.k1 + self.k2 * r2)
        if r2 > MAX_RADIUS * MAX_RADIUS:
            r = math.sqrt(r2)
            m, k1, k2 = MAX_RADIUS, self.k1, self.k2
            at_max = m * (1.0 + k1 * m * m + k2 * m**4)
            slope = 1.0 + 3.0 * k1 * m * m + 5.0 * k2 * m**4
            scale = (at_max + slope * (r - m)) / r
        return x * scale * f + self.cx_px, y * scale * f + self.cy_px

    def min_scale(self) -> float:
        """The least factor ``distort`` scales a pixel's distance from the centre by, any radius.

        The polynomial 1 + k1·u + k2·u² on u = r² ∈ [0, MAX_RADIUS²] at its ends
        and its vertex, and the linear extrapolation beyond, whose factor runs
        monotonically from the polynomial's at MAX_RADIUS toward its slope.
        """
        k1, k2, m2 = self.k1, self.k2, MAX_RADIUS * MAX_RADIUS
        factors = [1.0, 1.0 + m2 * (k1 + k2 * m2), 1.0 + 3.0 * k1 * m2 + 5.0 * k2 * m2 * m2]
        if k2 != 0.0 and 0.0 < -k1 / (2.0 * k2) < m2:
            u = -k1 / (2.0 * k2)
            factors.append(1.0 + u * (k1 + k2 * u))
        return min(factors)

    def undistort(self, pixels: np.ndarray) -> np.ndarray:
        """Lens pixels (N, 2) → pinhole pixels (OpenCV's iterative inverse of ``distort``)."""
        k = np.array(
            [[self.focal_px, 0.0, self.cx_px], [0.0, self.focal_px, self.cy_px], [0, 0, 1]]
        )
        dist = np.array([self.k1, self.k2, 0.0, 0.0])
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-9)
        points = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        return cv2.undistortPoints(points, k, dist, None, None, k, criteria).reshape(-1, 2)


def densify(points: np.ndarray, pieces: int) -> np.ndarray:
    """A closed polygon's vertices (N, D) with each edge cut into ``pieces`` equal parts."""
    if pieces <= 1:
        return points
    nxt = np.roll(points, -1, axis=0)
    steps = np.arange(pieces)[None, :, None] / pieces
    return (points[:, None, :] + steps * (nxt - points)[:, None, :]).reshape(-1, points.shape[1])
