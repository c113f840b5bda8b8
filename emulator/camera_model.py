"""The emulated camera's geometry: the ground truth the renderer draws with and tests check against.

The companion has its own projection code (it must not import the emulator);
this model is the reference it is measured against, so it is kept literal: a
pinhole with square pixels and the principal point at the image centre,
fixed to the body and looking along body +x pitched down by ``tilt_deg``.

Pixel coordinates are OpenCV's: (0, 0) is the centre of the top-left pixel,
u grows to the right and v downwards, so the image centre is
((w − 1)/2, (h − 1)/2). That is the convention of ``cv2.moments`` and of the
drawing functions, so a centroid measured on a rendered frame compares
directly with a projected point.

Frames: world z up; body FLU with R_wb = Rz(yaw)·Ry(pitch)·Rx(roll), positive
pitch nose down (``emulator.quadrotor.body_z_axis``); camera frame as OpenCV
uses it (x right, y down, z along the optical axis).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from emulator.scenario import CameraSpec


def body_to_world_rotation(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """R_wb = Rz(ψ)·Ry(θ)·Rx(φ), columns are the body FLU axes in the world frame."""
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


def camera_to_body_rotation(tilt_rad: float) -> np.ndarray:
    """R_bc: columns are the camera's x (image right), y (image down), z (optical axis) in FLU.

    The optical axis is body +x pitched down by the tilt; image right is body
    right (−y); image down completes the right-handed frame.
    """
    st, ct = math.sin(tilt_rad), math.cos(tilt_rad)
    return np.array(
        [
            [0.0, -st, ct],
            [-1.0, 0.0, 0.0],
            [0.0, -ct, -st],
        ]
    )


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics and mounting of the body-fixed camera, from the scenario's ``[camera]``."""

    width_px: int
    height_px: int
    focal_px: float
    cx_px: float
    cy_px: float
    tilt_rad: float

    @classmethod
    def from_spec(cls, spec: CameraSpec) -> PinholeCamera:
        half_width = spec.width_px / 2.0
        return cls(
            width_px=spec.width_px,
            height_px=spec.height_px,
            focal_px=half_width / math.tan(math.radians(spec.hfov_deg) / 2.0),
            cx_px=(spec.width_px - 1) / 2.0,
            cy_px=(spec.height_px - 1) / 2.0,
            tilt_rad=math.radians(spec.tilt_deg),
        )

    def intrinsic_matrix(self) -> np.ndarray:
        """K, for code that wants OpenCV's form."""
        return np.array(
            [
                [self.focal_px, 0.0, self.cx_px],
                [0.0, self.focal_px, self.cy_px],
                [0.0, 0.0, 1.0],
            ]
        )

    def camera_to_world_rotation(
        self, roll_rad: float, pitch_rad: float, yaw_rad: float
    ) -> np.ndarray:
        """R_wc: camera axes in the world frame for this attitude."""
        return body_to_world_rotation(roll_rad, pitch_rad, yaw_rad) @ camera_to_body_rotation(
            self.tilt_rad
        )

    def project_world_points(
        self, points_w: np.ndarray, cam_pos_w: np.ndarray, R_wc: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, 2) of world points (N, 3) and whether each is in front of the camera.

        Points behind the camera still get numbers (projected through the
        mirrored ray); the mask says which ones mean anything.
        """
        p_c = (np.asarray(points_w, dtype=float) - cam_pos_w) @ R_wc
        depth = p_c[:, 2]
        in_front = depth > 0.0
        safe = np.where(in_front, depth, -depth + 1e-12)
        pixels = np.empty((len(p_c), 2))
        pixels[:, 0] = self.focal_px * p_c[:, 0] / safe + self.cx_px
        pixels[:, 1] = self.focal_px * p_c[:, 1] / safe + self.cy_px
        return pixels, in_front

    def pixel_ray_world(self, u_px: float, v_px: float, R_wc: np.ndarray) -> np.ndarray:
        """Unit world direction of the ray through pixel (u, v)."""
        ray_c = np.array(
            [(u_px - self.cx_px) / self.focal_px, (v_px - self.cy_px) / self.focal_px, 1.0]
        )
        ray_w = R_wc @ ray_c
        return ray_w / np.linalg.norm(ray_w)
