"""Pixel → ground through the homography of the paper's §V.A (eq. 31–34, corrected).

The pad moves on a horizontal plane whose height below the camera is known
(paper assumptions 1–2: UAV height from telemetry minus the pad height), so
image and ground plane are related by a homography. As in the paper it is
built from reference pixels — the image corners (0, 0), (w, 0), (0, h),
(w, h) and the centre (w/2, h/2) — whose rays, turned into the world by the
camera rotation R_w, are intersected with the plane z = −height_above_pad
(coordinates relative to the UAV); the stacked point equations C·M' = 0
(eq. 31–32) are solved by SVD.

**Which direction.** Eq. 31 as printed builds M: ground → image, but eq. 33
applies M to the pixel (a, b) to get the ground offset, i.e. uses it as the
image → ground map. We build the image → ground map G *directly*: eq. 31
with the two planes' roles exchanged (pixel in the first columns, ground
coordinate in the last ones), so eq. 33 holds verbatim for G with the
corrected denominators (SPEC §3):

    e_x = (g00·a + g01·b + g02) / (g20·a + g21·b + g22)
    e_y = (g10·a + g11·b + g12) / (g20·a + g21·b + g22)

and no 3×3 inverse is needed. Both point sets are Hartley-normalised
before the SVD (centroid at the origin, mean distance √2), which is what
keeps the result within ~1e-9 of direct ray casting even when the reference
points span metres to hundreds of metres.

**The horizon.** At high tilt, or with the nose up, corner rays may miss the
plane or graze it hundreds of metres away. The paper's five pixels are used
when every one of their rays descends at least
``MIN_REFERENCE_DEPRESSION_DEG`` (normal flight with the 45° mount: the top
corners descend about 6°). Otherwise the five reference pixels become the
target pixel and the corners of a square around it, sized so that every
ray descends at least half as steeply as the target's (see
``_square_around``): the plane-to-plane map is exact, so any four
non-degenerate points give the same G, and points around the target make
the mapping an interpolation. (Pulling each corner towards the target
instead was tried and rejected: the pulled points fall on one image line —
a level line of the ray's world z — and with four of them pulled the
system is degenerate.) A target pixel whose own ray descends less than
``MIN_TARGET_DEPRESSION_DEG`` has no ground point worth flying on: None.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import cv2
import numpy as np

from companion.estimation.camera_geometry import Attitude, MountedCamera, camera_rotation

MIN_TARGET_DEPRESSION_DEG = 1.0
MIN_REFERENCE_DEPRESSION_DEG = 2.0
MIN_HEIGHT_ABOVE_PAD_M = 0.05

_MAX_SQUARE_HALF_PX = 160.0

_SIN_MIN_TARGET = math.sin(math.radians(MIN_TARGET_DEPRESSION_DEG))
_SIN_MIN_REFERENCE = math.sin(math.radians(MIN_REFERENCE_DEPRESSION_DEG))


Points = list[tuple[float, float]]


def reference_pixels(width_px: int, height_px: int) -> Points:
    """The paper's five reference pixels (§V.A): the four corners and the centre."""
    w, h = float(width_px), float(height_px)
    return [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h), (0.5 * w, 0.5 * h)]


def _hartley_normalise(points: Points) -> tuple[Points, float, tuple[float, float]]:
    """Points moved to their centroid and scaled to mean distance √2, with (scale, centroid)."""
    n = len(points)
    cx = sum(p[0] for p in points) / n
    cy = sum(p[1] for p in points) / n
    mean_dist = sum(math.hypot(x - cx, y - cy) for x, y in points) / n
    scale = math.sqrt(2.0) / mean_dist
    return [((x - cx) * scale, (y - cy) * scale) for x, y in points], scale, (cx, cy)


def _square_around(target_px: tuple[float, float], dz_row: list[float], dz_target: float) -> Points:
    """The target pixel and a square around it whose rays all descend at least half as steeply.

    The world z of the unnormalised ray is affine in (u, v) with gradient
    (dz_row[0], dz_row[1]), so over a square of half-size δ it rises at most
    δ·(|∂u| + |∂v|) above the target's; δ is chosen to keep that within half
    of the target's descent (and within a quarter of a 640-px image, which
    is plenty for conditioning). Four corners of a square and its centre are
    never degenerate (no three of the corners are collinear).
    """
    slope = abs(dz_row[0]) + abs(dz_row[1])
    half = min(_MAX_SQUARE_HALF_PX, 0.5 * abs(dz_target) / slope) if slope > 0.0 else 1.0
    u, v = target_px
    return [
        (u - half, v - half),
        (u + half, v - half),
        (u - half, v + half),
        (u + half, v + half),
        (u, v),
    ]


class _CameraConstants(NamedTuple):
    """What one camera's homographies share: K⁻¹ and its reference pixels, normalised once."""

    k_inv: np.ndarray
    pixels: Points
    normalised: tuple[Points, float, tuple[float, float]]


@functools.cache
def _camera_constants(camera: MountedCamera) -> _CameraConstants:
    """Built once per camera: the fix path runs 30 times a second and these never change."""
    intr = camera.intrinsics
    k_inv = np.array(
        [
            [1.0 / intr.fx_px, 0.0, -intr.cx_px / intr.fx_px],
            [0.0, 1.0 / intr.fy_px, -intr.cy_px / intr.fy_px],
            [0.0, 0.0, 1.0],
        ]
    )
    k_inv.flags.writeable = False
    pixels = reference_pixels(intr.width_px, intr.height_px)
    return _CameraConstants(k_inv, pixels, _hartley_normalise(pixels))


def homography_from_points(
    image_px: Points,
    ground_m: Points,
    image_normalised: tuple[Points, float, tuple[float, float]] | None = None,
) -> np.ndarray:
    """G (3×3) with [X, Y, 1] ~ G·[a, b, 1], solved from ≥ 4 pairs by SVD (eq. 31–32).

    Eq. 31 with image and ground exchanged: two rows per point,
    [a, b, 1, 0, 0, 0, −X·a, −X·b, −X] and [0, 0, 0, a, b, 1, −Y·a, −Y·b, −Y];
    G' is the right singular vector of the smallest singular value.
    ``image_normalised`` is ``_hartley_normalise(image_px)`` when the caller
    already has it (the paper's fixed reference pixels). Everything but the
    SVD is a handful of scalars, done on Python floats: as numpy calls it was
    most of a fix's cost.
    """
    img, s_img, (cx_img, cy_img) = image_normalised or _hartley_normalise(image_px)
    gnd, s_gnd, (cx_gnd, cy_gnd) = _hartley_normalise(ground_m)
    rows: list[tuple[float, ...]] = []
    for (a, b), (x, y) in zip(img, gnd, strict=True):
        rows.append((a, b, 1.0, 0.0, 0.0, 0.0, -x * a, -x * b, -x))
        rows.append((0.0, 0.0, 0.0, a, b, 1.0, -y * a, -y * b, -y))
    # OpenCV's SVD: the same decomposition as numpy's for a third of the call overhead.
    _, _, vt = cv2.SVDecomp(np.array(rows))
    h00, h01, h02, h10, h11, h12, h20, h21, h22 = vt[-1].tolist()
    # Undo the normalisations, G = T_gnd⁻¹ · Ĝ · T_img, with T = [[s, 0, −s·c_x], [0, s, −s·c_y],
    # [0, 0, 1]]: first M = Ĝ · T_img, column by column ...
    ox, oy = s_img * cx_img, s_img * cy_img
    m0 = (s_img * h00, s_img * h01, h02 - ox * h00 - oy * h01)
    m1 = (s_img * h10, s_img * h11, h12 - ox * h10 - oy * h11)
    m2 = (s_img * h20, s_img * h21, h22 - ox * h20 - oy * h21)
    # ... then T_gnd⁻¹ · M, row by row.
    inv = 1.0 / s_gnd
    g = np.array(
        [
            [inv * m0[k] + cx_gnd * m2[k] for k in range(3)],
            [inv * m1[k] + cy_gnd * m2[k] for k in range(3)],
            m2,
        ]
    )
    return g / g[2, 2] if abs(g[2, 2]) > 1e-12 else g


def ground_homography(
    height_above_pad_m: float,
    attitude: Attitude,
    camera: MountedCamera,
    target_px: tuple[float, float],
) -> np.ndarray | None:
    """Image → ground homography G valid around ``target_px``, or None if that pixel sees no ground.

    Ground coordinates are the world-frame (x, y) offset from the UAV of a
    point on the plane ``height_above_pad_m`` below it. ``target_px`` is
    needed because it decides where reference pixels above the horizon are
    pulled to (see the module docstring).
    """
    if height_above_pad_m < MIN_HEIGHT_ABOVE_PAD_M:
        return None
    constants = _camera_constants(camera)
    r_wc = camera_rotation(*attitude, camera.tilt_deg)
    # World directions of the unnormalised rays [(u − cx)/fx, (v − cy)/fy, 1]: affine in (u, v).
    (ax, bx, cx), (ay, by, cy), (az, bz, cz) = (r_wc @ constants.k_inv).tolist()

    def ray(u: float, v: float) -> tuple[float, float, float]:
        return ax * u + bx * v + cx, ay * u + by * v + cy, az * u + bz * v + cz

    tx, ty, tz = ray(*target_px)
    if tz > -_SIN_MIN_TARGET * math.sqrt(tx * tx + ty * ty + tz * tz):
        return None
    pixels, normalised = constants.pixels, constants.normalised
    dirs = [ray(u, v) for u, v in pixels]
    if any(
        dz > -_SIN_MIN_REFERENCE * math.sqrt(dx * dx + dy * dy + dz * dz) for dx, dy, dz in dirs
    ):
        pixels, normalised = _square_around(target_px, [az, bz, cz], tz), None
        dirs = [ray(u, v) for u, v in pixels]
    ground = [(-height_above_pad_m / dz * dx, -height_above_pad_m / dz * dy) for dx, dy, dz in dirs]
    return homography_from_points(pixels, ground, normalised)


def map_to_ground(g: np.ndarray, u_px: float, v_px: float) -> tuple[float, float]:
    """Eq. 33 (corrected denominators): the ground offset (e_x, e_y) of pixel (u, v) under G."""
    (g00, g01, g02), (g10, g11, g12), (g20, g21, g22) = g.tolist()
    w = g20 * u_px + g21 * v_px + g22
    return (g00 * u_px + g01 * v_px + g02) / w, (g10 * u_px + g11 * v_px + g12) / w


def map_points_to_ground(g: np.ndarray, points_px: np.ndarray) -> np.ndarray | None:
    """Eq. 33 for N pinhole pixels at once (N×2 ground offsets); None if any is past the horizon."""
    mapped = np.hstack([points_px, np.ones((len(points_px), 1))]) @ g.T
    w = mapped[:, 2]
    if len(w) == 0 or (np.any(w <= 0.0) if w[0] > 0.0 else np.any(w >= 0.0)):
        return None
    return mapped[:, :2] / w[:, None]


def _outline_on_ground(
    g: np.ndarray, outline_px: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
    """The polygon's ground vertices (x, y), the shoelace terms and twice its signed area."""
    if len(outline_px) < 3:
        return None
    ground = map_points_to_ground(g, outline_px)
    if ground is None:
        return None  # some vertex is at or beyond the horizon: no bounded polygon
    x, y = ground[:, 0], ground[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area2 = float(cross.sum())
    if abs(area2) < 1e-12:
        return None
    return x, y, cross, area2


def outline_centre_on_ground(g: np.ndarray, outline_px: np.ndarray) -> tuple[float, float] | None:
    """The area centroid, on the ground, of an image polygon (N×2 pinhole pixels) under G.

    A homography maps a flat disc's outline to the disc's outline, so this is the
    disc's centre; the image centroid mapped through G is not (perspective makes
    the near half look larger: a bias toward the UAV that grew to 0.15 m in the last
    metre of a descent). None when the polygon is degenerate or crosses the horizon.
    """
    polygon = _outline_on_ground(g, outline_px)
    if polygon is None:
        return None
    x, y, cross, area2 = polygon
    return float(((x + np.roll(x, -1)) * cross).sum() / (3.0 * area2)), float(
        ((y + np.roll(y, -1)) * cross).sum() / (3.0 * area2)
    )


def outline_area_on_ground(g: np.ndarray, outline_px: np.ndarray) -> float | None:
    """The ground area (m²) of an image polygon under G: exact for a flat shape at any size.

    The area a blob's pixel count and the Jacobian at its centroid give is a
    first-order one, good while the blob is small against the perspective's
    curvature (3 % small at 50-80 px of radius, 12 % beyond 100: ``HeightBiasTuning``).
    Mapping the outline's vertices has no such limit.
    """
    polygon = _outline_on_ground(g, outline_px)
    return None if polygon is None else 0.5 * abs(polygon[3])


def ground_jacobian(g: np.ndarray, u_px: float, v_px: float) -> np.ndarray:
    """∂(e_x, e_y)/∂(u, v) of eq. 33 at (u, v): metres per pixel, 2×2.

    This is how a pixel-noise standard deviation becomes a measurement
    covariance in metres: it grows with height and stretches along the
    viewing direction as the ray flattens, which a single height-scaled
    number would miss.
    """
    (g00, g01, _), (g10, g11, _), (g20, g21, g22) = g.tolist()
    w = g20 * u_px + g21 * v_px + g22
    ex, ey = map_to_ground(g, u_px, v_px)
    return (
        np.array(
            [
                [g00 - ex * g20, g01 - ex * g21],
                [g10 - ey * g20, g11 - ey * g21],
            ]
        )
        / w
    )


def pixel_to_ground(
    u_px: float,
    v_px: float,
    height_above_pad_m: float,
    attitude: Attitude,
    camera: MountedCamera,
) -> tuple[float, float] | None:
    """World-frame (dx, dy) from the UAV to where pixel (u, v) meets the pad plane, or None.

    None when the UAV is not above the plane or the pixel's ray does not
    come down to it (at or above the horizon, see the module docstring).
    """
    g = ground_homography(height_above_pad_m, attitude, camera, (u_px, v_px))
    if g is None:
        return None
    return map_to_ground(g, u_px, v_px)
