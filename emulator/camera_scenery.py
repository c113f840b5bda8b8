"""Real photographs as the field profile's ground and red clutter (scikit-image's sample data).

The ideal profile's ground is procedural noise (``camera_renderer``); the
field's is made of photographs that scikit-image ships in its wheel, so a
detector meets real texture statistics, not ones this project drew:

- ground: ``skimage.data.grass`` and ``gravel`` (grey-level photographs),
  tinted green and brown and blended by a smooth mask, mirrored into a
  seamless tile;
- red clutter: a crop of ``skimage.data.coffee`` — a glazed red cup and
  saucer, with real highlights and shading — for the car- and sign-like
  objects, and ``skimage.data.brick`` tinted terracotta for the roof.

Each is built once per process and read only (a campaign of thousands of
runs pays for it once per worker).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
import skimage.data

GRASS_BGR = np.array([55.0, 118.0, 78.0])
SOIL_BGR = np.array([72.0, 96.0, 112.0])
TERRACOTTA_BGR = np.array([45.0, 70.0, 185.0])
_RED_GLAZE_CROP = (slice(175, 300), slice(75, 225))  # rows, columns of coffee(): red glaze
PHOTO_GROUND_PX_PER_M = 20.0  # as the procedural ground: the texture slides, unprojected


def _tint(grey: np.ndarray, bgr: np.ndarray) -> np.ndarray:
    """A grey photograph coloured so that its mean becomes ``bgr`` (float BGR)."""
    g = grey.astype(np.float64) / float(grey.mean())
    return g[..., None] * bgr


def _half(image: np.ndarray) -> np.ndarray:
    """The photograph at half size: finer grain for the height the UAV flies at."""
    return cv2.resize(
        image, (image.shape[1] // 2, image.shape[0] // 2), interpolation=cv2.INTER_AREA
    )


def _mirror_tile(image: np.ndarray) -> np.ndarray:
    """The image and its mirror images, 2 × 2: a tile that repeats with no seam."""
    top = np.concatenate([image, image[:, ::-1]], axis=1)
    return np.concatenate([top, top[::-1]], axis=0)


@functools.cache
def photo_ground_texture() -> np.ndarray:
    """Grass with gravel patches from photographs, seamless, tiled 3 × 3 for windowing (BGR)."""
    grass = _mirror_tile(_half(skimage.data.grass()))
    gravel = _mirror_tile(_half(skimage.data.gravel()))
    h, w = grass.shape
    # Where the gravel shows: a smooth mask from a heavily blurred copy of the grass itself.
    mask = cv2.GaussianBlur(grass.astype(np.float32), (0, 0), 20.0)
    mask = np.clip((mask - mask.mean()) / (mask.std() + 1e-6) * 0.8 + 0.3, 0.0, 1.0)
    mask = _mirror_tile(mask[: h // 2, : w // 2])[..., None]
    tile = _tint(grass, GRASS_BGR) * (1.0 - mask) + _tint(gravel, SOIL_BGR) * mask
    tile = np.clip(tile, 0, 255).astype(np.uint8)
    # Three tiles a side: a window of a frame's size fits at any offset into one tile.
    texture = np.tile(tile, (3, 3, 1))
    texture.flags.writeable = False
    return texture


PHOTO_TILE_SHAPE = (512, 512)


@functools.cache
def red_glaze_texture() -> np.ndarray:
    """The red glaze of the coffee photograph (BGR): car paint and sign face."""
    rgb = skimage.data.coffee()[_RED_GLAZE_CROP]
    texture = np.ascontiguousarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    texture.flags.writeable = False
    return texture


@functools.cache
def terracotta_texture() -> np.ndarray:
    """The brick photograph tinted like roof tiles (BGR)."""
    texture = np.clip(_tint(skimage.data.brick(), TERRACOTTA_BGR), 0, 255).astype(np.uint8)
    texture.flags.writeable = False
    return texture


TEXTURES = {"red-glaze": red_glaze_texture, "terracotta": terracotta_texture}


@dataclass(frozen=True)
class TexturedPlane:
    """A flat textured object in the world: a rectangle or an octagon on a plane.

    The texture's x runs along ``u_axis`` over ``size_m[0]`` and its y along
    ``v_axis`` over ``size_m[1]`` (both unit world vectors), centred on
    ``centre_m``. ``octagon`` cuts the rectangle's corners (a road sign).
    """

    name: str
    centre_m: tuple[float, float, float]
    u_axis: tuple[float, float, float]
    v_axis: tuple[float, float, float]
    size_m: tuple[float, float]
    texture: str
    octagon: bool = False

    def outline_m(self) -> np.ndarray:
        """The outline's world vertices (N, 3), in order."""
        w, h = self.size_m
        if self.octagon:
            a = 0.5 - 0.5 / (1.0 + math.sqrt(2.0))  # the cut that makes a regular octagon
            st = [(a, 0), (1 - a, 0), (1, a), (1, 1 - a), (1 - a, 1), (a, 1), (0, 1 - a), (0, a)]
        else:
            st = [(0, 0), (1, 0), (1, 1), (0, 1)]
        return np.array([self.point_m(s * w, t * h) for s, t in st])

    def point_m(self, s_m: float, t_m: float) -> np.ndarray:
        """The world point at (s, t) metres from the texture's top-left corner."""
        w, h = self.size_m
        u, v = np.asarray(self.u_axis), np.asarray(self.v_axis)
        return np.asarray(self.centre_m) + (s_m - w / 2.0) * u + (t_m - h / 2.0) * v

    def texture_to_plane(self) -> np.ndarray:
        """Texture pixel [x, y, 1] → world point, as a 3 × 3 matrix of three world columns.

        The columns are the world step per texture pixel along x and along y
        and the world position of texture pixel (0, 0); for a camera pose the
        renderer makes it the texture → image homography K·R_cwᵀ·(M − [0 0 c]).
        """
        tex = TEXTURES[self.texture]()
        th, tw = tex.shape[:2]
        w, h = self.size_m
        u, v = np.asarray(self.u_axis), np.asarray(self.v_axis)
        origin = self.point_m(0.0, 0.0)
        return np.stack([u * (w / tw), v * (h / th), origin], axis=1)
