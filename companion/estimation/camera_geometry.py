"""The pinhole camera fixed to the airframe: intrinsics, its attitude in the world, pixel rays.

Everything that turns a pixel into a direction (or back) goes through this
module, so the homography (``ground_homography``), the estimator and the
tests that cast rays all agree on one convention.

Frames (see ``companion.messages``): world x, y horizontal, z up; body FLU
with R_wb = Rz(yaw)·Ry(pitch)·Rx(roll), positive pitch = nose down. The
camera frame is the usual computer-vision one — x right in the image, y
down in the image, z along the optical axis — so a pixel (u, v) has the ray
[(u − cx)/fx, (v − cy)/fy, 1]. The optical axis is body +x pitched down by
``tilt_deg`` (the paper's π/4 mount, §III).

Pixel coordinates are continuous with (0, 0) at the top-left corner of the
image: the image corners are (0, 0), (w, 0), (0, h), (w, h) and the centre
(w/2, h/2), as in the paper's §V.A. The centre of pixel (column i, row j)
is therefore (i + 0.5, j + 0.5).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np


class Attitude(NamedTuple):
    """Roll, pitch, yaw of the body in the world (FLU, positive pitch = nose down)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class CameraIntrinsics:
    """A pinhole with square pixels, and the lens's radial distortion if it was calibrated.

    Without a calibration it is built from the horizontal field of view (what
    camera data sheets and the scenario file, SPEC §5.1 ``[camera]``, give):
    fy = fx, the principal point at the image centre, no distortion. A real
    camera is calibrated (OpenCV's ``calibrateCamera``, a checkerboard): then
    ``focal_px``, ``principal_px`` and the radial ``k1``, ``k2`` are that
    calibration's numbers — never exactly the lens's own, and the estimator
    undistorts each detection with them (``undistort``).
    """

    width_px: int = 640
    height_px: int = 480
    hfov_deg: float = 90.0
    focal_px: float | None = None
    principal_px: tuple[float, float] | None = None
    k1: float = 0.0
    k2: float = 0.0

    def __post_init__(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0:
            raise ValueError(f"image size must be positive, got {self.width_px}×{self.height_px}")
        if not 0.0 < self.hfov_deg < 180.0:
            raise ValueError(f"hfov_deg must be in (0, 180), got {self.hfov_deg}")
        if self.focal_px is not None and self.focal_px <= 0.0:
            raise ValueError(f"focal_px must be positive, got {self.focal_px}")

    @property
    def fx_px(self) -> float:
        if self.focal_px is not None:
            return self.focal_px
        return 0.5 * self.width_px / math.tan(math.radians(0.5 * self.hfov_deg))

    @property
    def fy_px(self) -> float:
        return self.fx_px

    @property
    def cx_px(self) -> float:
        return 0.5 * self.width_px if self.principal_px is None else self.principal_px[0]

    @property
    def cy_px(self) -> float:
        return 0.5 * self.height_px if self.principal_px is None else self.principal_px[1]

    @property
    def distorted(self) -> bool:
        return self.k1 != 0.0 or self.k2 != 0.0

    def undistort(self, u_px: float, v_px: float) -> tuple[float, float]:
        """The pinhole pixel of a lens pixel, by OpenCV's iterative undistortion (the identity
        without distortion coefficients)."""
        if not self.distorted:
            return u_px, v_px
        k = self.matrix()
        point = np.array([[[u_px, v_px]]], dtype=np.float64)
        out = cv2.undistortPoints(point, k, np.array([self.k1, self.k2, 0.0, 0.0]), None, None, k)
        return float(out[0, 0, 0]), float(out[0, 0, 1])

    def undistort_points(self, points_px: np.ndarray) -> np.ndarray:
        """``undistort`` of an N×2 array of lens pixels at once."""
        if not self.distorted:
            return points_px
        k = self.matrix()
        pts = np.ascontiguousarray(points_px, dtype=np.float64).reshape(-1, 1, 2)
        out = cv2.undistortPoints(pts, k, np.array([self.k1, self.k2, 0.0, 0.0]), None, None, k)
        return out.reshape(-1, 2)

    @property
    def vfov_deg(self) -> float:
        return math.degrees(2.0 * math.atan(0.5 * self.height_px / self.fy_px))

    def matrix(self) -> np.ndarray:
        """K, the 3×3 camera matrix: pixel ~ K · ray."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )


@dataclass(frozen=True, slots=True)
class MountedCamera:
    """The intrinsics plus how the camera is fixed to the body (pitched down by ``tilt_deg``)."""

    intrinsics: CameraIntrinsics = CameraIntrinsics()
    tilt_deg: float = 45.0


def body_rotation(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """R_wb = Rz(yaw)·Ry(pitch)·Rx(roll): body (FLU) vectors → world vectors."""
    sr, cr = math.sin(roll_rad), math.cos(roll_rad)
    sp, cp = math.sin(pitch_rad), math.cos(pitch_rad)
    sy, cy = math.sin(yaw_rad), math.cos(yaw_rad)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@functools.cache
def body_from_camera(tilt_deg: float) -> np.ndarray:
    """R_bc: camera axes (x right, y down, z optical) as body (FLU) vectors, one per column.

    The optical axis is body +x turned nose-down by the tilt, [cos t, 0, −sin t];
    image right is body −y; image down completes the right-handed frame.
    """
    st, ct = math.sin(math.radians(tilt_deg)), math.cos(math.radians(tilt_deg))
    r_bc = np.array([[0.0, -st, ct], [-1.0, 0.0, 0.0], [0.0, -ct, -st]])
    r_bc.flags.writeable = False  # cached (one per tilt): shared by every caller
    return r_bc


def camera_rotation(
    roll_rad: float, pitch_rad: float, yaw_rad: float, tilt_deg: float
) -> np.ndarray:
    """R_world_from_camera = R_wb · R_bc: what the paper calls R_w in §V.A."""
    return body_rotation(roll_rad, pitch_rad, yaw_rad) @ body_from_camera(tilt_deg)


def pixel_ray(u_px: float, v_px: float, intr: CameraIntrinsics) -> np.ndarray:
    """Unit direction, in the camera frame, of the ray through pixel (u, v)."""
    ray = np.array([(u_px - intr.cx_px) / intr.fx_px, (v_px - intr.cy_px) / intr.fy_px, 1.0])
    return ray / np.linalg.norm(ray)


def project_to_pixel(
    point_camera: np.ndarray, intr: CameraIntrinsics
) -> tuple[float, float] | None:
    """Pixel (u, v) of a point given in the camera frame, or None when it is behind the camera.

    The inverse of ``pixel_ray`` up to scale; it lets a renderer or a test
    put a known world point into the image with exactly the geometry the
    estimator inverts.
    """
    x, y, z = (float(c) for c in point_camera)
    if z <= 0.0:
        return None
    return intr.cx_px + intr.fx_px * x / z, intr.cy_px + intr.fy_px * y / z


def world_offset_to_pixel(
    offset_world_m: np.ndarray, attitude: Attitude, camera: MountedCamera
) -> tuple[float, float] | None:
    """Pixel of a point at ``offset_world_m`` from the camera (world axes), or None if behind it.

    The pixel may lie outside the image; callers decide whether that counts
    as visible.
    """
    r_wc = camera_rotation(*attitude, camera.tilt_deg)
    return project_to_pixel(r_wc.T @ np.asarray(offset_world_m, dtype=float), camera.intrinsics)
