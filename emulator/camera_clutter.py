"""The field's clutter planes as the renderer keeps them, and a cheap test for "not in view".

Most frames see none of the clutter (a car, a sign, a roof beside the path:
``emulator.realism.clutter``), and projecting each plane's outline through
the lens only to find it off the frame was a fifth of the field's rendering
(issue 14: the field may cost at most 1.5× the ideal). ``out_of_view`` tests
a sphere round the plane against the ray slopes no lens pixel reaches, in a
few float operations, and says True only when projecting the plane would
draw nothing either: the frames are the same with it as without.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from emulator.camera_lens import LensDistortion
from emulator.camera_model import PinholeCamera
from emulator.camera_scenery import TEXTURES, TexturedPlane

Slopes = tuple[float, float, float, float]
_MARGIN_M = 1e-6  # past a plane by at least this: the pixels' rounding cannot bring it back


@dataclass(frozen=True, slots=True)
class ClutterPlane:
    """A textured plane with what every frame needs of it computed once."""

    outline_w: np.ndarray
    plane: np.ndarray  # texture pixel [x, y, 1] → world (``TexturedPlane.texture_to_plane``)
    texture: np.ndarray
    corners_w: np.ndarray  # the texture's four corners in the world
    centre_w: tuple[float, float, float]
    radius_m: float  # of a sphere about ``centre_w`` holding the outline


def clutter_plane(plane: TexturedPlane) -> ClutterPlane:
    """The renderer's record of ``plane`` (its corners computed as the renderer did per frame)."""
    outline_w = plane.outline_m()
    to_plane = plane.texture_to_plane()
    texture = TEXTURES[plane.texture]()
    th, tw = texture.shape[:2]
    corners_t = np.array([[0.0, 0.0, 1.0], [tw, 0.0, 1.0], [tw, th, 1.0], [0.0, th, 1.0]])
    centre = outline_w.mean(axis=0)
    radius = float(np.linalg.norm(outline_w - centre, axis=1).max())
    return ClutterPlane(
        outline_w,
        to_plane,
        texture,
        corners_t @ to_plane.T,
        (float(centre[0]), float(centre[1]), float(centre[2])),
        radius * (1.0 + 1e-9) + 1e-9,
    )


def unseen_slopes(
    model: PinholeCamera, lens: LensDistortion | None, shape: tuple[int, int]
) -> Slopes | None:
    """Ray slopes x/z, y/z in the camera frame beyond which no lens pixel is in the frame.

    (left, right, top, bottom): a point with x/z below ``left`` has a pinhole
    pixel left of c_x − c_x / s, s the least the lens ever scales a radius by,
    so the lens images it left of the frame; and so on. None when the lens can
    shrink a radius to nothing (no such slope then).
    """
    scale = 1.0 if lens is None else lens.min_scale()
    if scale <= 1e-3:
        return None
    scale *= 1.0 - 1e-6  # room for the rounding of the pixels the test stands in for
    h, w = shape
    f = model.focal_px * scale
    return (-model.cx_px / f, (w - model.cx_px) / f, -model.cy_px / f, (h - model.cy_px) / f)


def out_of_view(
    clutter: ClutterPlane, slopes: Slopes | None, cam: np.ndarray, rows: list[list[float]]
) -> bool:
    """Whether the plane's bounding sphere lies wholly beyond one of the ``slopes``.

    ``rows`` is R_wc as lists (world → camera: v_c = v_w · R_wc). One-sided:
    each outline vertex, clipped to the near plane or not, is inside the
    sphere, so beyond the same slope, so the renderer would draw nothing.
    """
    if slopes is None:
        return False
    dx = clutter.centre_w[0] - float(cam[0])
    dy = clutter.centre_w[1] - float(cam[1])
    dz = clutter.centre_w[2] - float(cam[2])
    x = dx * rows[0][0] + dy * rows[1][0] + dz * rows[2][0]
    y = dx * rows[0][1] + dy * rows[1][1] + dz * rows[2][1]
    z = dx * rows[0][2] + dy * rows[1][2] + dz * rows[2][2]
    r = clutter.radius_m + 1e-6
    left, right, top, bottom = slopes
    # The signed distance of the centre from the plane through the camera with slope k.
    if (
        x - left * z < -r * math.sqrt(1.0 + left * left)
        or x - right * z > r * math.sqrt(1.0 + right * right)
        or y - top * z < -r * math.sqrt(1.0 + top * top)
        or y - bottom * z > r * math.sqrt(1.0 + bottom * bottom)
    ):
        return True
    # The sphere of a 6 m roof reaches far past its outline: its vertices, all beyond one
    # plane (so is the outline clipped to the near plane, inside their convex hull).
    beyond = [True, True, True, True]
    for vx, vy, vz in clutter.outline_w.tolist():
        dx, dy, dz = vx - float(cam[0]), vy - float(cam[1]), vz - float(cam[2])
        x = dx * rows[0][0] + dy * rows[1][0] + dz * rows[2][0]
        y = dx * rows[0][1] + dy * rows[1][1] + dz * rows[2][1]
        z = dx * rows[0][2] + dy * rows[1][2] + dz * rows[2][2]
        beyond[0] &= x - left * z < -_MARGIN_M
        beyond[1] &= x - right * z > _MARGIN_M
        beyond[2] &= y - top * z < -_MARGIN_M
        beyond[3] &= y - bottom * z > _MARGIN_M
    return any(beyond)
