"""The polygons an emulated frame is drawn from, and drawing them over the ground in one pass.

``CameraRenderer`` projects the world (sky, clutter, rover, pad, disc, sun,
occluders) into a list of fills in OpenCV's fixed point; this module turns
that list into the frame's pixels. Kept apart so that the part that has to
be cheap (a frame every 1/30 s in fast mode) and the part that has to be
exact (the geometry) can each be read, and held to their references, alone:
``tests/test_camera_renderer.py`` holds ``compose_frame`` to drawing every
fill into a full copy of the ground and exposing it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from emulator.camera_effects import apply_blur, shade_table

BGR = tuple[int, int, int]
PixelBox = tuple[int, int, int, int]
"""(x0, y0, x1, y1) in frame pixels, x1 and y1 past the last column and row."""

_SHIFT_BITS = 4  # OpenCV's fixed-point polygon coordinates: 1/16 pixel
NOISE_OFFSET = 128
"""The sensor-noise plane is stored in uint8 offset by this; ``compose_frame`` takes it off."""

Fill = tuple[np.ndarray, BGR, bool]  # fixed-point pixel vertices, colour, convex


@dataclass(frozen=True, slots=True)
class TextureFill:
    """A photograph warped onto a world plane, drawn inside its (fixed-point) outline."""

    points: np.ndarray
    texture: np.ndarray
    homography: np.ndarray  # texture pixels → frame pixels


@dataclass(frozen=True, slots=True)
class ShadeFill:
    """A region whose pixels are darkened (``lift`` < 0: × (1 + lift)) or lifted toward white."""

    points: np.ndarray
    lift: float


AnyFill = Fill | TextureFill | ShadeFill


def fixed_point(pixels: np.ndarray) -> np.ndarray:
    """Pixel coordinates in OpenCV's fixed point (``_SHIFT_BITS`` fractional bits)."""
    return np.round(pixels * (1 << _SHIFT_BITS)).astype(np.int32)


def colour_fill(pixels: np.ndarray, colour: BGR, convex: bool, shift_px: np.ndarray | None) -> Fill:
    """A flat fill; ``shift_px`` moves it in the image first (the red disc's jitter)."""
    if shift_px is not None:
        pixels = pixels + shift_px
    return fixed_point(pixels), colour, convex


def _fill_points(fill: AnyFill) -> np.ndarray:
    return fill[0] if isinstance(fill, tuple) else fill.points


def _draw_special(box: np.ndarray, fill: TextureFill | ShadeFill, x0: int, y0: int) -> None:
    """Draw a textured or shading fill into ``box`` (whose top-left is frame pixel (x0, y0))."""
    h, w = box.shape[:2]
    local = fill.points - np.array([x0 << _SHIFT_BITS, y0 << _SHIFT_BITS], np.int32)
    bx, by, bw, bh = cv2.boundingRect(local)
    sx0, sy0 = max(bx >> _SHIFT_BITS, 0), max(by >> _SHIFT_BITS, 0)
    sx1 = min(((bx + bw) >> _SHIFT_BITS) + 2, w)
    sy1 = min(((by + bh) >> _SHIFT_BITS) + 2, h)
    if sx1 <= sx0 or sy1 <= sy0:
        return
    region = box[sy0:sy1, sx0:sx1]
    mask = np.zeros(region.shape[:2], np.uint8)
    origin = np.array([sx0 << _SHIFT_BITS, sy0 << _SHIFT_BITS], np.int32)
    cv2.fillPoly(mask, [local - origin], 255, cv2.LINE_8, _SHIFT_BITS)
    if isinstance(fill, TextureFill):
        shift = np.array([[1.0, 0.0, -(x0 + sx0)], [0.0, 1.0, -(y0 + sy0)], [0.0, 0.0, 1.0]])
        warped = cv2.warpPerspective(
            fill.texture, shift @ fill.homography, (sx1 - sx0, sy1 - sy0), flags=cv2.INTER_LINEAR
        )
        cv2.copyTo(warped, mask, region)
        return
    cv2.copyTo(cv2.LUT(region, shade_table(fill.lift)), mask, region)


def compose_frame(
    ground: np.ndarray,
    noise: np.ndarray,
    fills: list[AnyFill],
    gain: float,
    blur: tuple[np.ndarray, PixelBox] | None = None,
) -> np.ndarray:
    """Exposure and sensor noise over the ground, and the filled polygons, in one pass.

    The frame is ``gain · scene + noise`` per pixel (``cv2.addWeighted``,
    noise stored offset by ``NOISE_OFFSET``; ``noise`` is the frame's window
    of the plane, so it has the frame's shape). Outside the polygons'
    bounding box the scene is the ground texture itself, so that part is
    exposed straight from the texture, and only the box is copied, drawn on
    and exposed — the same pixels as drawing into a full copy first, minus
    the copy and the second pass, which were a sixth of a frame's cost.
    """
    h, w = noise.shape[:2]
    offset = -float(NOISE_OFFSET)
    box_px = fills_box(fills, (h, w))
    if box_px is None:  # nothing drawn in the frame: the exposed ground alone
        return cv2.addWeighted(ground, gain, noise, 1.0, offset)
    x0, y0, x1, y1 = box_px
    image = np.empty_like(ground)
    # Around the box: the ground exposed straight into the frame (four bands, any empty).
    for rows, cols in (
        (slice(0, y0), slice(0, w)),
        (slice(y1, h), slice(0, w)),
        (slice(y0, y1), slice(0, x0)),
        (slice(y0, y1), slice(x1, w)),
    ):
        if rows.start < rows.stop and cols.start < cols.stop:
            cv2.addWeighted(
                ground[rows, cols], gain, noise[rows, cols], 1.0, offset, dst=image[rows, cols]
            )
    # In the box: the ground copied, drawn on, then exposed in place.
    box = image[y0:y1, x0:x1]
    np.copyto(box, ground[y0:y1, x0:x1])
    origin = np.array([x0 << _SHIFT_BITS, y0 << _SHIFT_BITS], np.int32)
    for fill in fills:
        if not isinstance(fill, tuple):
            _draw_special(box, fill, x0, y0)
            continue
        points, colour, convex = fill
        local = points - origin
        if convex:
            cv2.fillConvexPoly(box, local, colour, cv2.LINE_AA, _SHIFT_BITS)
        else:
            cv2.fillPoly(box, [local], colour, cv2.LINE_AA, _SHIFT_BITS)
    if blur is not None:
        # Smeared around the rover only: what the detector looks at (static scenery
        # blurs with the camera alone, and smearing the whole box cost 3 ms a frame).
        kernel, (bx0, by0, bx1, by1) = blur
        margin = kernel.shape[0]
        apply_blur(
            box[
                max(by0 - y0 - margin, 0) : max(by1 - y0 + margin, 0),
                max(bx0 - x0 - margin, 0) : max(bx1 - x0 + margin, 0),
            ],
            kernel,
        )
    cv2.addWeighted(box, gain, noise[y0:y1, x0:x1], 1.0, offset, dst=box)
    return image


def fills_box(fills: list[AnyFill], shape: tuple[int, int]) -> PixelBox | None:
    """The box in a frame of ``shape`` holding every fill, or None when none reaches it."""
    if not fills:
        return None
    h, w = shape
    bx, by, bw, bh = cv2.boundingRect(np.concatenate([_fill_points(f) for f in fills]))
    # Anti-aliased edges reach a pixel past a vertex: grow the box by two.
    x0 = max(bx >> _SHIFT_BITS, 2) - 2
    y0 = max(by >> _SHIFT_BITS, 2) - 2
    x1 = min(((bx + bw - 1) >> _SHIFT_BITS) + 3, w)
    y1 = min(((by + bh - 1) >> _SHIFT_BITS) + 3, h)
    return None if x1 <= x0 or y1 <= y0 else (x0, y0, x1, y1)
