"""The emulated camera: what the UAV's camera sees, cheap enough for 30 Hz in fast mode.

Fast mode must stay ≥ 20× real time with a frame every 1/30 s *and* the
detector on it, so a frame is flat colours drawn with OpenCV's polygon fill
over a precomputed ground texture, plus precomputed sensor noise shifted by a
random offset: no per-pixel Python, no per-frame warp. What matters to the
detector is there: a cluttered green/brown ground with no saturated red, the
dark rover body, the grey pad, the red disc in correct perspective (projected
by ``emulator.camera_model``), a slowly drifting exposure, sensor noise, and
the disturbances of the scenario (target jitter, lost frames).

The ground texture is only loosely tied to the world (it slides with the
UAV's horizontal position at a fixed pixels-per-metre) so the background is
not static; its perspective is not modelled because nothing measures it. The
geometry that is measured (rover, pad, disc, distractors, occluders) is exact.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from companion.messages import CameraFrame, RoverState, Vec3
from emulator.camera_clutter import ClutterPlane, clutter_plane, out_of_view, unseen_slopes
from emulator.camera_effects import (
    GLARE_STRENGTH,
    ExposureSteps,
    FieldCamera,
    clip_to_rectangle,
    glare_spot,
    motion_blur_kernel,
    uav_shadow_spot,
)
from emulator.camera_fills import (
    BGR,
    NOISE_OFFSET,
    AnyFill,
    PixelBox,
    ShadeFill,
    TextureFill,
    colour_fill,
    compose_frame,
    fills_box,
    fixed_point,
)
from emulator.camera_lens import densify
from emulator.camera_model import PinholeCamera
from emulator.camera_scenery import (
    PHOTO_GROUND_PX_PER_M,
    PHOTO_TILE_SHAPE,
    photo_ground_texture,
)
from emulator.scenario import CameraSpec, DisturbanceSpec, RoverSpec

Indices = np.ndarray | slice

TARGET_RED_BGR: BGR = (40, 35, 195)
PAD_GREY_BGR: BGR = (150, 150, 150)
BODY_TOP_BGR: BGR = (52, 50, 55)
BODY_SIDE_BGR: tuple[BGR, BGR] = (38, 36, 40), (28, 27, 30)
SKY_BGR: BGR = (235, 205, 170)
_GRASS_BGR = np.array([55.0, 118.0, 78.0])
_SOIL_BGR = np.array([72.0, 96.0, 112.0])

TARGET_DIAMETER_M = 0.5
_CIRCLE_VERTICES = 48
_NEAR_M = 0.05
_TEXTURE_SHAPE = (512, 768)
GROUND_TEXTURE_PX_PER_M = 20.0
_NOISE_MARGIN_PX = 64


@dataclass(frozen=True)
class GroundDisc:
    """A flat red disc lying on the ground: a distractor the detector must not take for the pad."""

    centre_m: Vec3
    radius_m: float
    colour_bgr: BGR = TARGET_RED_BGR


@dataclass(frozen=True)
class WorldPolygon:
    """A flat world polygon drawn over everything else (e.g. a mast or wire above the pad)."""

    vertices_m: tuple[Vec3, ...]
    colour_bgr: BGR = (70, 70, 70)


@dataclass(frozen=True)
class RoverBody:
    """The dark box under the pad; the UAV mostly sees its top around the pad."""

    length_m: float = 1.4
    width_m: float = 1.0


_SCALAR_POINTS = 16  # up to this many points are projected in Python floats (``_pixels``)
_PAD_EDGE_PIECES = 6  # a distorting lens bends the pad's edges: each drawn as six segments
_SKY_EDGE_PIECES = 8


def _circle(radius_m: float, count: int = _CIRCLE_VERTICES) -> np.ndarray:
    angles = np.linspace(0.0, 2.0 * math.pi, count, endpoint=False)
    return np.stack([radius_m * np.cos(angles), radius_m * np.sin(angles), np.zeros(count)], 1)


def _clip_near(points_c: np.ndarray) -> np.ndarray:
    """Sutherland–Hodgman against z = near in camera coordinates: the part of a polygon in front."""
    kept = []
    count = len(points_c)
    for i in range(count):
        a, b = points_c[i], points_c[(i + 1) % count]
        a_in, b_in = a[2] >= _NEAR_M, b[2] >= _NEAR_M
        if a_in:
            kept.append(a)
        if a_in != b_in:
            s = (_NEAR_M - a[2]) / (b[2] - a[2])
            kept.append(a + s * (b - a))
    return np.array(kept) if kept else np.empty((0, 3))


SCENERY_SEED = 20240521  # the emulated field's ground: fixed scenery, see _ground_texture


def _periodic_noise(
    rng: np.random.Generator, shape: tuple[int, int], scale_px: float
) -> np.ndarray:
    """Smooth noise that tiles seamlessly (filtered in frequency), normalised to [0, 1]."""
    spectrum = np.fft.rfft2(rng.standard_normal(shape))
    fy = np.fft.fftfreq(shape[0])[:, None]
    fx = np.fft.rfftfreq(shape[1])[None, :]
    spectrum *= np.exp(-((fx**2 + fy**2) * (2.0 * math.pi * scale_px) ** 2) / 2.0)
    field = np.fft.irfft2(spectrum, s=shape)
    field -= field.min()
    return field / max(float(field.max()), 1e-12)


@functools.cache
def _ground_texture(seed: int = SCENERY_SEED) -> np.ndarray:
    """Grass and soil patches with mid-scale brightness clutter, tiled 2 × 2 for windowing.

    The field is scenery, not noise: one texture (built once per process, read
    only) serves every run. Building it costs more than a short landing's
    worth of frames, which a campaign of thousands of runs should not pay
    each time; a run's randomness is in exposure, noise offsets, jitter and
    drops, all drawn from the run's own generator.
    """
    rng = np.random.default_rng(seed)
    patches = _periodic_noise(rng, _TEXTURE_SHAPE, 40.0)
    soil = np.clip((patches - 0.35) * 3.0, 0.0, 1.0)[..., None]
    clutter = 0.75 + 0.5 * _periodic_noise(rng, _TEXTURE_SHAPE, 3.0)[..., None]
    grain = 1.0 + 0.06 * rng.standard_normal((*_TEXTURE_SHAPE, 1))
    tile = (_GRASS_BGR * (1.0 - soil) + _SOIL_BGR * soil) * clutter * grain
    tile = np.clip(tile, 0, 255).astype(np.uint8)
    texture = np.tile(tile, (2, 2, 1))
    texture.flags.writeable = False
    return texture


@functools.cache
def _sensor_noise(shape: tuple[int, int], std: float, seed: int = SCENERY_SEED) -> np.ndarray:
    """Gaussian noise planes stored offset by 128 in uint8, larger than a frame to window into.

    One plane per process (read only); each frame takes a window at a random
    offset drawn from the run's generator, so frames differ and runs stay
    pure functions of their seed.
    """
    rng = np.random.default_rng(seed + 1)
    noise = rng.normal(0.0, std, (shape[0] + _NOISE_MARGIN_PX, shape[1] + _NOISE_MARGIN_PX, 3))
    plane = np.clip(np.rint(noise) + NOISE_OFFSET, 0, 255).astype(np.uint8)
    plane.flags.writeable = False
    return plane


class CameraRenderer:
    """Renders the scenario's camera view; randomness (exposure, noise, jitter, drops) from ``rng``.

    ``distractors`` and ``occluders`` add scene objects for tests and what-if
    scenarios; ``sensor_noise_std`` is in grey levels; the exposure gain is an
    Ornstein–Uhlenbeck process around 1 with ``gain_std`` and ``gain_tau_s``.
    """

    # Indices into the rover-frame points built in __init__: the box corners
    # (bottom 0..3, top 4..7, each ordered (x−, y−), (x−, y+), (x+, y−),
    # (x+, y+)), then the pad's outline (4 corners, densified under a lens),
    # then the disc's outline (``_PAD`` and ``_DISC``, set in __init__).
    _TOP = np.array([4, 6, 7, 5])
    _FRONT = np.array([2, 3, 7, 6])
    _BACK = np.array([0, 4, 5, 1])
    _LEFT = np.array([1, 5, 7, 3])
    _RIGHT = np.array([0, 2, 6, 4])

    def __init__(
        self,
        camera: CameraSpec,
        disturbance: DisturbanceSpec,
        rover: RoverSpec,
        rng: np.random.Generator,
        *,
        distractors: Sequence[GroundDisc] = (),
        occluders: Sequence[WorldPolygon] = (),
        body: RoverBody = RoverBody(),
        sensor_noise_std: float = 3.0,
        gain_std: float = 0.12,
        gain_tau_s: float = 4.0,
        field: FieldCamera | None = None,
    ) -> None:
        self.model = PinholeCamera.from_spec(camera)
        self.field = field
        self._disturbance = disturbance
        self._rng = rng
        self._shape = (camera.height_px, camera.width_px)
        self._gain_std = gain_std
        self._gain_tau_s = gain_tau_s
        self._gain_state: float | None = None
        self._last_t_s = 0.0
        self._seq = 0

        photo = field is not None and field.photo_ground
        self._texture = photo_ground_texture() if photo else _ground_texture()
        self._tile_shape = PHOTO_TILE_SHAPE if photo else _TEXTURE_SHAPE
        self._ground_px_per_m = PHOTO_GROUND_PX_PER_M if photo else GROUND_TEXTURE_PX_PER_M
        self._noise = _sensor_noise(self._shape, float(sensor_noise_std))

        # Rover-frame geometry, origin at the pad's top centre, x along the heading.
        half_l, half_w, h = body.length_m / 2.0, body.width_m / 2.0, rover.pad_height_m
        self._half_body = (half_l, half_w)
        box = [[x, y, z] for z in (-h, 0.0) for x in (-half_l, half_l) for y in (-half_w, half_w)]
        p = rover.pad_size_m / 2.0
        pad = np.array([[-p, -p, 0.0], [p, -p, 0.0], [p, p, 0.0], [-p, p, 0.0]])
        lens = field.lens if field is not None else None
        self._lens = lens if lens is not None and lens.active else None
        if self._lens is not None:
            pad = densify(pad, _PAD_EDGE_PIECES)
        disc = _circle(TARGET_DIAMETER_M / 2.0)
        self._PAD = slice(8, 8 + len(pad))
        self._DISC = slice(8 + len(pad), 8 + len(pad) + _CIRCLE_VERTICES)
        self._rover_points = np.concatenate([np.array(box), pad, disc])
        self._sky_frame = self._visible_pinhole_frame()
        self._exposure_steps: ExposureSteps | None = None
        self._clutter: list[ClutterPlane] = []
        self._view_slopes: tuple[float, float, float, float] | None = None
        self._last_pad_px: tuple[float, np.ndarray] | None = None
        if field is not None:
            self._sun = field.sun_direction
            rng_field = np.random.default_rng(field.seed_sequence)
            self._exposure_steps = ExposureSteps(
                field.exposure_step_std, field.exposure_step_rate_hz, rng_field
            )
            self._clutter = [clutter_plane(plane) for plane in field.clutter]
            self._view_slopes = unseen_slopes(self.model, self._lens, self._shape)
        self._distractors = [
            (np.asarray(d.centre_m, dtype=float) + _circle(d.radius_m), d.colour_bgr)
            for d in distractors
        ]
        self._occluders = [(np.asarray(o.vertices_m, dtype=float), o.colour_bgr) for o in occluders]

    def _exposure_gain(self, t_s: float) -> float:
        """Slow drift of the global brightness, as auto-exposure chasing clouds would give."""
        if self._gain_state is None:
            self._gain_state = float(self._rng.normal(0.0, self._gain_std))
        else:
            decay = math.exp(-max(t_s - self._last_t_s, 0.0) / self._gain_tau_s)
            kick = self._gain_std * math.sqrt(1.0 - decay * decay)
            self._gain_state = self._gain_state * decay + kick * float(self._rng.normal())
        self._last_t_s = t_s
        return min(1.5, max(0.5, 1.0 + self._gain_state))

    def render(
        self,
        t_s: float,
        uav_position_m: Sequence[float] | np.ndarray,
        roll: float,
        pitch: float,
        yaw: float,
        rover_state: RoverState,
    ) -> CameraFrame | None:
        """The frame captured at ``t_s``, or None when the scenario's frame dropout strikes."""
        gain = self._exposure_gain(t_s)
        if self._exposure_steps is not None:
            gain = min(2.0, max(0.3, gain * self._exposure_steps.gain(t_s)))
        seq = self._seq
        self._seq += 1
        if self._disturbance.frame_dropout > 0.0 and (
            self._rng.random() < self._disturbance.frame_dropout
        ):
            return None
        jitter = np.zeros(2)
        if self._disturbance.pixel_noise_px > 0.0:
            jitter = self._rng.normal(0.0, self._disturbance.pixel_noise_px, 2)

        cam = np.asarray(uav_position_m, dtype=float)
        R_wc = self.model.camera_to_world_rotation(roll, pitch, yaw)
        fills: list[AnyFill] = []
        sky = self._sky_polygon(R_wc)
        if sky is not None:
            fills.append((fixed_point(sky), SKY_BGR, False))
        if self._clutter:
            rows = R_wc.tolist()
            for clutter in self._clutter:
                if not self._out_of_view(clutter, cam, rows):
                    self._project_texture(fills, clutter, cam, R_wc)
        for points_w, colour in self._distractors:
            self._project(fills, points_w, [(slice(None), colour)], cam, R_wc)
        first_rover_fill = len(fills)
        self._project_rover(fills, cam, R_wc, rover_state, jitter)
        blur = None
        if self.field is not None:
            self._project_sun(fills, cam, R_wc, rover_state)
            kernel = self._blur_kernel(t_s, cam, R_wc, rover_state)
            rover_box = fills_box(fills[first_rover_fill:], self._shape)
            if kernel is not None and rover_box is not None:
                blur = (kernel, rover_box)
        for points_w, colour in self._occluders:
            self._project(fills, points_w, [(slice(None), colour)], cam, R_wc, convex=False)
        image = self._compose(self._ground_window(cam, yaw), fills, gain, blur)
        return CameraFrame(t_s=t_s, image_bgr=image, seq=seq)

    def _out_of_view(self, clutter: ClutterPlane, cam: np.ndarray, rows: list[list[float]]) -> bool:
        """Whether the plane certainly shows nowhere in the frame (``out_of_view``)."""
        return out_of_view(clutter, self._view_slopes, cam, rows)

    def _project_texture(
        self, fills: list[AnyFill], clutter: ClutterPlane, cam: np.ndarray, R_wc: np.ndarray
    ) -> None:
        """A textured world plane: its outline (clipped to the near plane) and its homography."""
        outline_c = (clutter.outline_w - cam) @ R_wc
        if outline_c[:, 2].max() < _NEAR_M:
            return
        if outline_c[:, 2].min() < _NEAR_M:
            outline_c = _clip_near(outline_c)
            if len(outline_c) < 3:
                return
        outline_px = self._pixels(outline_c)
        h, w = self._shape
        (x0, y0), (x1, y1) = outline_px.min(axis=0), outline_px.max(axis=0)
        if x1 < 0.0 or y1 < 0.0 or x0 >= w or y0 >= h:
            return  # wholly outside the frame: no warp, no fill
        # Texture → frame: the homography through the texture's four corners as the lens
        # images them (exact for the pinhole, the lens's bend spread evenly over the object).
        texture = clutter.texture
        th, tw = texture.shape[:2]
        corners_t = np.array([[0.0, 0.0], [tw, 0.0], [tw, th], [0.0, th]], np.float32)
        corners_c = (clutter.corners_w - cam) @ R_wc
        if corners_c[:, 2].min() >= _NEAR_M:
            homography = cv2.getPerspectiveTransform(
                corners_t, self._pixels(corners_c).astype(np.float32)
            )
        else:
            m = self.model
            k = np.array([[m.focal_px, 0.0, m.cx_px], [0.0, m.focal_px, m.cy_px], [0, 0, 1.0]])
            shifted = clutter.plane.copy()
            shifted[:, 2] -= cam
            homography = k @ R_wc.T @ shifted
        fills.append(TextureFill(fixed_point(outline_px), texture, homography))

    def _project_sun(
        self, fills: list[AnyFill], cam: np.ndarray, R_wc: np.ndarray, rover: RoverState
    ) -> None:
        """The UAV's shadow and the sun's glare where they fall on the rover's top."""
        field = self.field
        assert field is not None
        sun = self._sun
        pad_z = rover.position_m[2]
        c, s = math.cos(rover.heading_rad), math.sin(rover.heading_rad)
        rx, ry = rover.position_m[0], rover.position_m[1]
        half_l, half_w = self._half_body
        reach = math.hypot(half_l, half_w)
        for spot, lift in (
            (uav_shadow_spot(cam, pad_z, sun), -field.shadow_depth),
            (glare_spot(cam, pad_z, sun, field.glare_lobe_deg), GLARE_STRENGTH),
        ):
            if spot is None or lift == 0.0:
                continue
            # Far beside the rover by its centre and reach, with room for the outline's
            # rounding: the test below would cull it too, so its outline is not built.
            far = math.hypot(float(spot.centre[0]) - rx, float(spot.centre[1]) - ry)
            if far > (reach + spot.reach_m) * (1.0 + 1e-9) + 1e-6:
                continue
            outline = spot.outline()
            centre = outline.mean(axis=0)
            radius = float(np.abs(outline - centre).max()) * math.sqrt(2.0)
            if math.hypot(centre[0] - rx, centre[1] - ry) > reach + radius:
                continue  # falls beside the rover: nothing glossy or shaded to draw
            # Into the rover's frame, cut to its top, back into the world at the pad's height.
            dx, dy = outline[:, 0] - rx, outline[:, 1] - ry
            local = np.stack([c * dx + s * dy, -s * dx + c * dy], axis=1)
            cut = clip_to_rectangle(local, half_l, half_w)
            if len(cut) < 3:
                continue
            world = np.empty((len(cut), 3))
            world[:, 0] = rx + c * cut[:, 0] - s * cut[:, 1]
            world[:, 1] = ry + s * cut[:, 0] + c * cut[:, 1]
            world[:, 2] = pad_z
            points_c = (world - cam) @ R_wc
            if points_c[:, 2].min() >= _NEAR_M:
                fills.append(ShadeFill(fixed_point(self._pixels(points_c)), lift))

    def _blur_kernel(
        self, t_s: float, cam: np.ndarray, R_wc: np.ndarray, rover: RoverState
    ) -> np.ndarray | None:
        """Motion blur from the pad's pixel velocity since the last frame × the exposure time."""
        field = self.field
        assert field is not None
        centre_c = (np.asarray(rover.position_m, dtype=float) - cam) @ R_wc
        if centre_c[2] < _NEAR_M:
            self._last_pad_px = None
            return None
        pixel = self._pixels(centre_c[None, :])[0]
        last, self._last_pad_px = self._last_pad_px, (t_s, pixel)
        if last is None or t_s <= last[0] or field.exposure_time_s <= 0.0:
            return None
        velocity = (pixel - last[1]) / (t_s - last[0])
        return motion_blur_kernel(velocity * field.exposure_time_s)

    def _ground_window(self, cam: np.ndarray, yaw: float) -> np.ndarray:
        """The ground texture's window under the camera (a read-only view), slid with the UAV."""
        th, tw = self._tile_shape
        forward = cam[0] * math.cos(yaw) + cam[1] * math.sin(yaw)
        left = -cam[0] * math.sin(yaw) + cam[1] * math.cos(yaw)
        oy = round(-forward * self._ground_px_per_m) % th
        ox = round(-left * self._ground_px_per_m) % tw
        h, w = self._shape
        return self._texture[oy : oy + h, ox : ox + w]

    def _compose(
        self,
        ground: np.ndarray,
        fills: list[AnyFill],
        gain: float,
        blur: tuple[np.ndarray, PixelBox] | None = None,
    ) -> np.ndarray:
        """``compose_frame`` with a window of the noise plane drawn from the run's generator."""
        h, w = self._shape
        oy = int(self._rng.integers(0, _NOISE_MARGIN_PX))
        ox = int(self._rng.integers(0, _NOISE_MARGIN_PX))
        noise = self._noise[oy : oy + h, ox : ox + w]
        return compose_frame(ground, noise, fills, gain, blur)

    def _sky_polygon(self, R_wc: np.ndarray) -> np.ndarray | None:
        """The part of the image whose rays point upwards: the frame cut by the horizon."""
        m = self.model
        corners = self._sky_frame
        # World z of the ray through (u, v) is linear in (u, v): a·u + b·v + c.
        a = R_wc[2, 0] / m.focal_px
        b = R_wc[2, 1] / m.focal_px
        c = R_wc[2, 2] - a * m.cx_px - b * m.cy_px
        up = (corners @ np.array([a, b]) + c).tolist()
        if max(up) <= 0.0:
            return None
        if min(up) > 0.0:
            return self._lens_outline(corners)
        kept = []
        for i in range(4):
            j = (i + 1) % 4
            if up[i] > 0.0:
                kept.append(corners[i])
            if (up[i] > 0.0) != (up[j] > 0.0):
                s = up[i] / (up[i] - up[j])
                kept.append(corners[i] + s * (corners[j] - corners[i]))
        return self._lens_outline(np.array(kept))

    def _lens_outline(self, pixels: np.ndarray) -> np.ndarray:
        """A pinhole-pixel polygon as the lens draws it (edges bent), or itself without a lens."""
        if self._lens is None:
            return pixels
        return self._lens.distort(densify(pixels, _SKY_EDGE_PIECES))

    def _visible_pinhole_frame(self) -> np.ndarray:
        """The pinhole-pixel rectangle that the lens maps onto (at least) the whole frame."""
        h, w = self._shape
        corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
        if self._lens is None:
            return corners
        border = self._lens.undistort(densify(corners, 16))
        x0, y0 = border.min(axis=0)
        x1, y1 = border.max(axis=0)
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])

    def _project_rover(
        self,
        fills: list[AnyFill],
        cam: np.ndarray,
        R_wc: np.ndarray,
        rover: RoverState,
        jitter: np.ndarray,
    ) -> None:
        """Body faces turned to the camera, then pad, then the red disc (jittered in the image)."""
        ch, sh = math.cos(rover.heading_rad), math.sin(rover.heading_rad)
        rot = np.array([[ch, -sh, 0.0], [sh, ch, 0.0], [0.0, 0.0, 1.0]])
        origin = np.asarray(rover.position_m, dtype=float)
        cam_r = (rot.T @ (cam - origin)).tolist()  # the camera in the rover's frame, for culling
        half_l, half_w = self._half_body
        polygons: list[tuple[Indices, BGR]] = []
        if cam_r[0] > half_l:
            polygons.append((self._FRONT, BODY_SIDE_BGR[0]))
        elif cam_r[0] < -half_l:
            polygons.append((self._BACK, BODY_SIDE_BGR[0]))
        if cam_r[1] > half_w:
            polygons.append((self._LEFT, BODY_SIDE_BGR[1]))
        elif cam_r[1] < -half_w:
            polygons.append((self._RIGHT, BODY_SIDE_BGR[1]))
        if cam_r[2] > 0.0:  # above the pad's surface, so the top is in sight
            polygons.append((self._TOP, BODY_TOP_BGR))
            polygons.append((self._PAD, PAD_GREY_BGR))
            polygons.append((self._DISC, TARGET_RED_BGR))
        points_w = self._rover_points @ rot.T + origin
        self._project(fills, points_w, polygons, cam, R_wc, jitter=jitter)

    def _project(
        self,
        fills: list[AnyFill],
        points_w: np.ndarray,
        polygons: Sequence[tuple[Indices, BGR]],
        cam: np.ndarray,
        R_wc: np.ndarray,
        *,
        convex: bool = True,
        jitter: np.ndarray | None = None,
    ) -> None:
        """Project planar world polygons (vertex indices into ``points_w``) to fills, in order.

        All vertices are projected at once; only when some lie behind the
        near plane is each polygon clipped on its own. ``jitter`` moves the
        red disc (the last polygon, if it is the disc) in the image.
        """
        points_c = (points_w - cam) @ R_wc
        if points_c[:, 2].min() >= _NEAR_M:
            pixels = self._pixels(points_c)
            fixed = fixed_point(pixels)  # all vertices at once; the jittered disc on its own
            for indices, colour in polygons:
                if jitter is not None and indices is self._DISC:
                    fills.append(colour_fill(pixels[indices], colour, convex, jitter))
                else:
                    fills.append((fixed[indices], colour, convex))
            return
        for indices, colour in polygons:
            clipped = _clip_near(points_c[indices])
            if len(clipped) >= 3:
                shift = jitter if jitter is not None and indices is self._DISC else None
                fills.append(colour_fill(self._pixels(clipped), colour, convex, shift))

    def _pixels(self, points_c: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3), in front of the camera, → the pixels the lens puts them at.

        A few points (an outline of four, the pad's centre) go through Python floats:
        the same operations as the arrays', so the same pixels, without numpy's cost
        per call, which the field's lens and clutter paid some 130 times a simulated second.
        """
        m = self.model
        if 0 < len(points_c) <= _SCALAR_POINTS:
            f, cx, cy, lens = m.focal_px, m.cx_px, m.cy_px, self._lens
            out = []
            for x, y, z in points_c.tolist():
                k = f / z
                u, v = x * k + cx, y * k + cy
                out.append((u, v) if lens is None else lens.distort_xy(u, v))
            return np.array(out)
        pixels = points_c[:, :2] * (m.focal_px / points_c[:, 2:3])
        pixels += (m.cx_px, m.cy_px)
        return pixels if self._lens is None else self._lens.distort(pixels)
