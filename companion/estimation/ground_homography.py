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

import numpy as np

from companion.estimation.camera_geometry import Attitude, MountedCamera, camera_rotation

MIN_TARGET_DEPRESSION_DEG = 1.0
MIN_REFERENCE_DEPRESSION_DEG = 2.0
MIN_HEIGHT_ABOVE_PAD_M = 0.05

_MAX_SQUARE_HALF_PX = 160.0

_SIN_MIN_TARGET = math.sin(math.radians(MIN_TARGET_DEPRESSION_DEG))
_SIN_MIN_REFERENCE = math.sin(math.radians(MIN_REFERENCE_DEPRESSION_DEG))


def reference_pixels(width_px: int, height_px: int) -> np.ndarray:
    """The paper's five reference pixels (§V.A): the four corners and the centre, 5×2."""
    w, h = float(width_px), float(height_px)
    return np.array([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h], [0.5 * w, 0.5 * h]])


def _hartley_normalise(points: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Points moved to their centroid and scaled to mean distance √2, with (scale, centroid)."""
    # np.mean's own arithmetic (sum, then divide) without its Python wrapper: 30 times a second.
    centroid = np.add.reduce(points, axis=0) / len(points)
    centred = points - centroid
    mean_dist = float(np.add.reduce(np.sqrt(centred[:, 0] ** 2 + centred[:, 1] ** 2))) / len(points)
    scale = math.sqrt(2.0) / mean_dist
    return centred * scale, scale, centroid


def _square_around(
    target_px: tuple[float, float], dz_row: np.ndarray, dz_target: float
) -> np.ndarray:
    """The target pixel and a square around it whose rays all descend at least half as steeply.

    The world z of the unnormalised ray is affine in (u, v) with gradient
    (dz_row[0], dz_row[1]), so over a square of half-size δ it rises at most
    δ·(|∂u| + |∂v|) above the target's; δ is chosen to keep that within half
    of the target's descent (and within a quarter of a 640-px image, which
    is plenty for conditioning). Four corners of a square and its centre are
    never degenerate (no three of the corners are collinear).
    """
    slope = abs(float(dz_row[0])) + abs(float(dz_row[1]))
    half = min(_MAX_SQUARE_HALF_PX, 0.5 * abs(dz_target) / slope) if slope > 0.0 else 1.0
    u, v = target_px
    return np.array(
        [
            [u - half, v - half],
            [u + half, v - half],
            [u - half, v + half],
            [u + half, v + half],
            [u, v],
        ]
    )


class _CameraConstants(NamedTuple):
    """What one camera's homographies share: K⁻¹ and its reference pixels, normalised once."""

    k_inv: np.ndarray
    pixels: np.ndarray
    normalised: tuple[np.ndarray, float, np.ndarray]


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
    pixels = reference_pixels(intr.width_px, intr.height_px)
    normalised = _hartley_normalise(pixels)
    for array in (k_inv, pixels, *normalised[::2]):
        array.flags.writeable = False
    return _CameraConstants(k_inv, pixels, normalised)


def homography_from_points(
    image_px: np.ndarray,
    ground_m: np.ndarray,
    image_normalised: tuple[np.ndarray, float, np.ndarray] | None = None,
) -> np.ndarray:
    """G (3×3) with [X, Y, 1] ~ G·[a, b, 1], solved from ≥ 4 pairs by SVD (eq. 31–32).

    Eq. 31 with image and ground exchanged: two rows per point,
    [a, b, 1, 0, 0, 0, −X·a, −X·b, −X] and [0, 0, 0, a, b, 1, −Y·a, −Y·b, −Y];
    G' is the right singular vector of the smallest singular value.
    ``image_normalised`` is ``_hartley_normalise(image_px)`` when the caller
    already has it (the paper's fixed reference pixels).
    """
    img, s_img, c_img = image_normalised or _hartley_normalise(image_px)
    gnd, s_gnd, c_gnd = _hartley_normalise(ground_m)
    n = image_px.shape[0]
    c = np.zeros((2 * n, 9))
    c[0::2, 0:2] = img
    c[0::2, 2] = 1.0
    c[1::2, 3:5] = img
    c[1::2, 5] = 1.0
    c[0::2, 6:8] = -gnd[:, :1] * img
    c[0::2, 8] = -gnd[:, 0]
    c[1::2, 6:8] = -gnd[:, 1:] * img
    c[1::2, 8] = -gnd[:, 1]
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    g_normalised = vt[-1].reshape(3, 3)
    # Undo the normalisations: G = T_gnd⁻¹ · Ĝ · T_img.
    t_img = np.array(
        [[s_img, 0.0, -s_img * c_img[0]], [0.0, s_img, -s_img * c_img[1]], [0, 0, 1.0]]
    )
    t_gnd_inv = np.array([[1.0 / s_gnd, 0.0, c_gnd[0]], [0.0, 1.0 / s_gnd, c_gnd[1]], [0, 0, 1.0]])
    g = t_gnd_inv @ g_normalised @ t_img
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
    pixels, normalised = constants.pixels, constants.normalised
    # World directions of the unnormalised rays [(u − cx)/fx, (v − cy)/fy, 1]: affine in (u, v).
    to_world = r_wc @ constants.k_inv
    target = np.array([target_px[0], target_px[1], 1.0])
    d_target = to_world @ target
    dx, dy, dz = d_target.tolist()
    if dz > -_SIN_MIN_TARGET * math.sqrt(dx * dx + dy * dy + dz * dz):
        return None
    dirs = pixels @ to_world[:, :2].T + to_world[:, 2]
    norms = np.sqrt(np.add.reduce(dirs * dirs, axis=1))
    if (dirs[:, 2] > -_SIN_MIN_REFERENCE * norms).any():
        pixels = _square_around(target_px, to_world[2], float(d_target[2]))
        normalised = None
        dirs = pixels @ to_world[:, :2].T + to_world[:, 2]
    scale = -height_above_pad_m / dirs[:, 2]
    ground = dirs[:, :2] * scale[:, None]
    return homography_from_points(pixels, ground, normalised)


def map_to_ground(g: np.ndarray, u_px: float, v_px: float) -> tuple[float, float]:
    """Eq. 33 (corrected denominators): the ground offset (e_x, e_y) of pixel (u, v) under G."""
    (g00, g01, g02), (g10, g11, g12), (g20, g21, g22) = g.tolist()
    w = g20 * u_px + g21 * v_px + g22
    return (g00 * u_px + g01 * v_px + g02) / w, (g10 * u_px + g11 * v_px + g12) / w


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
