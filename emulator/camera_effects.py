"""What the field profile's camera adds to a frame: sun, exposure, motion blur, lens, clutter.

``FieldCamera`` gathers it for ``CameraRenderer``; each part is a small
piece of geometry or image work kept cheap enough for 30 Hz in fast mode
(the field profile may cost at most 1.5× the ideal one, SPEC issue 14):

- **Sun**: one direction per run (elevation from the profile, azimuth drawn
  per seed). The UAV's shadow (a disc of the airframe's size) falls on the
  rover's top along it, and a glossy pad shows the sun's specular glare
  where its reflection meets the camera — exactly the spot ahead of the
  UAV when it descends *toward* the sun along its glide slope.
- **Exposure**: auto-exposure steps (a cloud, a bright patch): at random
  times the gain jumps by a log-normal factor and the AE loop brings it
  back within about a second.
- **Motion blur**: during the exposure the pad's image moves by its pixel
  velocity × the exposure time; the drawn region is smeared along that
  line (a normalised line kernel).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from emulator.camera_lens import LensDistortion
from emulator.camera_scenery import TexturedPlane

UAV_SHADOW_RADIUS_M = 0.35
"""Half the span of a 0.7 m quadrotor with its propellers: the shadow it casts."""
GLARE_STRENGTH = 0.85
"""How far toward white the glare's core lifts a pixel (a glossy pad in full sun)."""
AE_RECOVERY_S = 1.0
"""The auto-exposure loop's time constant (libcamera's AGC settles in a few frames)."""
MIN_BLUR_PX = 0.75
MAX_BLUR_PX = 40.0
"""Longer smears are held at this length: the pad is then a streak either way, and a far
off-frame pad (its pixel racing near the near plane) must not ask for a giant kernel."""
_OUTLINE_VERTICES = 24


@dataclass(frozen=True)
class FieldCamera:
    """Everything the field profile adds to one UAV's camera (see the module docstring)."""

    lens: LensDistortion | None = None
    exposure_time_s: float = 0.0
    exposure_step_std: float = 0.0
    exposure_step_rate_hz: float = 0.0
    shadow_depth: float = 0.0
    glare_lobe_deg: float = 0.0
    sun_elevation_deg: float = 45.0
    sun_azimuth_rad: float = 0.0
    clutter: tuple[TexturedPlane, ...] = ()
    photo_ground: bool = False
    seed_sequence: np.random.SeedSequence = field(default_factory=lambda: np.random.SeedSequence(0))

    @property
    def sun_direction(self) -> np.ndarray:
        """Unit world vector toward the sun."""
        e, a = math.radians(self.sun_elevation_deg), self.sun_azimuth_rad
        return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


def clip_to_rectangle(points: np.ndarray, half_x: float, half_y: float) -> np.ndarray:
    """A convex 2-D polygon (N, 2) cut to |x| ≤ half_x, |y| ≤ half_y (Sutherland–Hodgman).

    A polygon wholly inside (the UAV's shadow on the rover's top, mostly) is
    returned as the cut would return it, without the cut's Python loop.
    """
    if bool((np.abs(points[:, 0]) <= half_x).all() and (np.abs(points[:, 1]) <= half_y).all()):
        return np.array(points, dtype=float)
    poly = [tuple(p) for p in points.tolist()]
    for axis, limit in ((0, half_x), (0, -half_x), (1, half_y), (1, -half_y)):
        if not poly:
            break
        sign = 1.0 if limit > 0 else -1.0
        bound = abs(limit)
        kept = []
        for i, a in enumerate(poly):
            b = poly[(i + 1) % len(poly)]
            a_in, b_in = sign * a[axis] <= bound, sign * b[axis] <= bound
            if a_in:
                kept.append(a)
            if a_in != b_in:
                s = (sign * bound - a[axis]) / (b[axis] - a[axis])
                kept.append((a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])))
        poly = kept
    return np.array(poly) if poly else np.empty((0, 2))


@dataclass(frozen=True, slots=True)
class Spot:
    """An ellipse on a horizontal plane: a centre, its semi-axis ``along_m`` on the unit ``axis``.

    Kept as numbers until the outline is needed: most frames the shadow and the
    glare fall beside the rover, and ``reach_m`` lets the renderer see that
    before paying for an outline it would throw away.
    """

    centre: np.ndarray
    axis: np.ndarray
    along_m: float
    across_m: float

    @property
    def reach_m(self) -> float:
        """An upper bound on how far any outline vertex is from the centre in x or y, × √2.

        The renderer culls with (largest |coordinate offset| of the outline) × √2;
        each offset is at most the semi-major axis, whatever the ellipse's turn.
        """
        return max(self.along_m, self.across_m) * math.sqrt(2.0)

    def outline(self) -> np.ndarray:
        """(N, 2) outline of the ellipse."""
        return _ellipse(self.centre, self.axis, self.along_m, self.across_m)


def _ellipse(centre: np.ndarray, axis: np.ndarray, along_m: float, across_m: float) -> np.ndarray:
    """(N, 2) outline of an ellipse with semi-axis ``along_m`` on the unit ``axis``."""
    normal = np.array([-axis[1], axis[0]])
    return centre + np.outer(along_m * _COS, axis) + np.outer(across_m * _SIN, normal)


_ANGLES = np.linspace(0.0, 2.0 * math.pi, _OUTLINE_VERTICES, endpoint=False)
_COS, _SIN = np.cos(_ANGLES), np.sin(_ANGLES)


_EAST = np.array([1.0, 0.0])
_EAST.flags.writeable = False


def uav_shadow_spot(camera_m: np.ndarray, plane_z_m: float, sun: np.ndarray) -> Spot | None:
    """The UAV's shadow on the horizontal plane z = ``plane_z_m`` (world), or None."""
    height = float(camera_m[2]) - plane_z_m
    if height <= 0.0 or sun[2] <= 0.0:
        return None
    centre = np.asarray(camera_m[:2], dtype=float) - height / sun[2] * sun[:2]
    return Spot(centre, _EAST, UAV_SHADOW_RADIUS_M, UAV_SHADOW_RADIUS_M)


def uav_shadow_xy(camera_m: np.ndarray, plane_z_m: float, sun: np.ndarray) -> np.ndarray | None:
    """The UAV's shadow on the horizontal plane z = ``plane_z_m`` (world (N, 2)), or None."""
    spot = uav_shadow_spot(camera_m, plane_z_m, sun)
    return None if spot is None else spot.outline()


def glare_spot(
    camera_m: np.ndarray, plane_z_m: float, sun: np.ndarray, lobe_deg: float
) -> Spot | None:
    """The sun's specular spot on the plane z = ``plane_z_m`` as the camera sees it, or None.

    The mirror point P of a horizontal surface lies toward the sun's
    azimuth, (height / tan e) from below the camera; a glossy but not
    mirror-smooth surface spreads it over a lobe of half-angle ``lobe_deg``:
    an ellipse d·tan δ across and d·tan δ / sin e along, d = |CP|.
    """
    height = float(camera_m[2]) - plane_z_m
    horizontal = math.hypot(sun[0], sun[1])
    if height <= 0.0 or sun[2] <= 0.0 or lobe_deg <= 0.0 or horizontal < 1e-9:
        return None
    azimuth = sun[:2] / horizontal
    centre = np.asarray(camera_m[:2], dtype=float) + height * horizontal / sun[2] * azimuth
    d = height / sun[2]
    across = d * math.tan(math.radians(lobe_deg))
    return Spot(centre, azimuth, across / sun[2], across)


def glare_xy(
    camera_m: np.ndarray, plane_z_m: float, sun: np.ndarray, lobe_deg: float
) -> np.ndarray | None:
    """The outline (world (N, 2)) of ``glare_spot``, or None."""
    spot = glare_spot(camera_m, plane_z_m, sun, lobe_deg)
    return None if spot is None else spot.outline()


@functools.lru_cache(maxsize=16)
def shade_table(lift: float) -> np.ndarray:
    """What shading by ``lift`` makes of each grey level, as a 256-entry table for ``cv2.LUT``.

    A shade covers much of the rover's top seen from low down, and gathering its
    pixels through a boolean index, shading them in float and scattering them back
    cost 0.6 ms a frame; a lookup through the mask is a tenth of that. The table
    is the float32 arithmetic the pixels had, applied to every level once, so the
    frame is the same bit for bit.
    """
    levels = np.arange(256, dtype=np.float32)
    if lift < 0.0:
        levels *= 1.0 + lift
    else:
        levels += (255.0 - levels) * lift
    table = levels.astype(np.uint8)
    table.flags.writeable = False
    return table


class ExposureSteps:
    """Auto-exposure's jumps: a log-normal step at Poisson times, recovering with AE_RECOVERY_S."""

    def __init__(self, std: float, rate_hz: float, rng: np.random.Generator) -> None:
        self.std = std
        self.rate_hz = rate_hz
        self._rng = rng
        self._log_gain = 0.0
        self._t_s: float | None = None

    def gain(self, t_s: float) -> float:
        if self.std <= 0.0 or self.rate_hz <= 0.0:
            return 1.0
        if self._t_s is not None:
            dt = max(0.0, t_s - self._t_s)
            self._log_gain *= math.exp(-dt / AE_RECOVERY_S)
            if self._rng.random() < 1.0 - math.exp(-self.rate_hz * dt):
                self._log_gain += float(self._rng.normal(0.0, self.std))
        self._t_s = t_s
        return math.exp(self._log_gain)


_SPLAT_DX = np.array([0, 1, 0, 1])
_SPLAT_DY = np.array([0, 0, 1, 1])


def motion_blur_kernel(blur_px: np.ndarray) -> np.ndarray | None:
    """A normalised line kernel smearing by the vector ``blur_px``, or None below MIN_BLUR_PX.

    The line is sampled four times a pixel and each sample splatted bilinearly
    (a sub-pixel line, not a staircase), all samples at once and accumulated in
    the order of a loop over them (``np.add.at``), so the kernel is the loop's
    to the bit without its Python cost (a frame's blur was 60 µs of it).
    """
    length = math.hypot(float(blur_px[0]), float(blur_px[1]))
    if not length >= MIN_BLUR_PX:  # also NaN
        return None
    if length > MAX_BLUR_PX:
        blur_px = blur_px * (MAX_BLUR_PX / length)
        length = MAX_BLUR_PX
    half = math.ceil(length / 2.0)
    size = 2 * half + 1
    steps = max(2, math.ceil(length * 4))
    along = np.linspace(-0.5, 0.5, steps)
    x = half + along * float(blur_px[0])
    y = half + along * float(blur_px[1])
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    weights = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=1)
    xs = (x0[:, None] + _SPLAT_DX).astype(np.intp).ravel()
    ys = (y0[:, None] + _SPLAT_DY).astype(np.intp).ravel()
    inside = (xs >= 0) & (xs < size) & (ys >= 0) & (ys < size)
    kernel = np.zeros((size, size), np.float32)
    np.add.at(kernel, (ys[inside], xs[inside]), weights.ravel()[inside])
    return kernel / kernel.sum()


_DIRECT_FILTER_MAX = 11
"""OpenCV filters 8-bit images with kernels up to 11 × 11 directly, tap by tap, and larger
ones (from 130 coefficients) through the DFT, which the trimmed kernel must not change."""


def apply_blur(region: np.ndarray, kernel: np.ndarray | None) -> None:
    """Smear ``region`` (a view, changed in place) with ``kernel``.

    A line kernel is mostly zero rows and columns (a horizontal smear of 5 px
    is a 5 × 5 kernel of two rows); up to ``_DIRECT_FILTER_MAX`` it is cut to
    its non-zero part, anchored where its centre was: OpenCV sums the same
    taps in the same order over the same replicated border, so the pixels are
    the same, and the rows it need not walk were a quarter of the blur's cost.
    """
    if kernel is None or not region.size:
        return
    anchor = (-1, -1)
    if kernel.shape[0] <= _DIRECT_FILTER_MAX:
        rows = np.flatnonzero(kernel.any(axis=1))
        cols = np.flatnonzero(kernel.any(axis=0))
        half = kernel.shape[0] // 2
        anchor = (half - int(cols[0]), half - int(rows[0]))
        kernel = np.ascontiguousarray(kernel[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1])
    cv2.filter2D(region, -1, kernel, dst=region, anchor=anchor, borderType=cv2.BORDER_REPLICATE)
