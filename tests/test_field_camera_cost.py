"""The field camera's shortcuts (issue 14: the field at most 1.5× the ideal's cost) change no pixel.

Each shortcut is held to the computation it stands in for, on frames where
it matters: the clutter's view test to projecting every plane, the shading
table to shading in float, the lens's least scale to the lens itself, and the
detector's one box per red patch to the paper's detector on the whole frame.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from companion.estimation.camera_geometry import CameraIntrinsics
from companion.estimation.target_selection import undistort_detection, undistortion_area_scale
from companion.messages import CameraFrame
from companion.sensing.red_target_detector import RedTargetDetector
from emulator.camera_clutter import ClutterPlane
from emulator.camera_effects import (
    MAX_BLUR_PX,
    MIN_BLUR_PX,
    FieldCamera,
    apply_blur,
    clip_to_rectangle,
    motion_blur_kernel,
    shade_table,
)
from emulator.camera_lens import MAX_RADIUS, LensDistortion
from emulator.camera_model import PinholeCamera
from emulator.camera_renderer import CameraRenderer
from emulator.realism import FIELD
from emulator.realism.camera_field import field_camera
from emulator.rover_motion import RoverMotion
from emulator.scenario import CameraSpec, DisturbanceSpec, RoverSpec, StraightPath

CAMERA = CameraSpec()
ROVER = RoverSpec(path=StraightPath(), speed_mps=2.0)


class _NoViewTest(CameraRenderer):
    """Projects every clutter plane, as the renderer did before its view test."""

    def _out_of_view(self, clutter: ClutterPlane, cam: np.ndarray, rows: list[list[float]]) -> bool:
        return False


class _CountingViewTest(CameraRenderer):
    culled = 0

    def _out_of_view(self, clutter: ClutterPlane, cam: np.ndarray, rows: list[list[float]]) -> bool:
        out = super()._out_of_view(clutter, cam, rows)
        type(self).culled += out
        return out


def test_culling_clutter_out_of_view_leaves_every_frame_as_it_was():
    """400 poses about the clutter, near and far, tilted and turned, some planes behind the
    camera or cut by its near plane: the frames are the same with the view test as without."""
    motion = RoverMotion(ROVER)
    field = field_camera(FIELD, CAMERA, motion, seed=4, index=0, max_time_s=120.0)
    fast = _CountingViewTest(
        CAMERA, DisturbanceSpec(), ROVER, np.random.default_rng(1), field=field
    )
    slow = _NoViewTest(CAMERA, DisturbanceSpec(), ROVER, np.random.default_rng(1), field=field)
    rng = np.random.default_rng(11)
    drawn = 0
    for i in range(400):
        target = field.clutter[i % len(field.clutter)].centre_m
        uav = np.asarray(target) + rng.uniform([-25, -25, -1], [25, 25, 25])
        uav[2] = max(uav[2], 0.3)
        attitude = rng.uniform([-0.6, -0.6, -math.pi], [0.6, 0.6, math.pi])
        rover = motion.state_at(float(rng.uniform(0.0, 40.0)))
        a = fast.render(i / 30.0, uav, *attitude, rover)
        b = slow.render(i / 30.0, uav, *attitude, rover)
        assert a is not None and b is not None
        assert np.array_equal(a.image_bgr, b.image_bgr), f"pose {i}"
        drawn += bool(np.any(a.image_bgr[..., 2] > 150))
    assert _CountingViewTest.culled > 300  # the test did cull, and still some clutter was drawn
    assert drawn > 20


@pytest.mark.parametrize("lift", [-0.5, -0.35, 0.85, 0.2])
def test_the_shading_table_is_the_float_shading_of_every_level(lift):
    levels = np.arange(256, dtype=np.uint8).reshape(16, 16)
    pixels = levels.astype(np.float32)
    if lift < 0.0:
        pixels *= 1.0 + lift
    else:
        pixels += (255.0 - pixels) * lift
    assert np.array_equal(shade_table(lift)[levels], pixels.astype(np.uint8))


@pytest.mark.parametrize(
    "k1, k2", [(FIELD.lens_k1, FIELD.lens_k2), (-0.2, 0.0), (0.1, 0.02), (-0.3, 0.1), (0.0, 0.0)]
)
def test_the_lens_never_scales_a_radius_below_its_least_scale(k1, k2):
    model = PinholeCamera.from_spec(CAMERA)
    lens = LensDistortion(k1, k2, model.focal_px, model.cx_px, model.cy_px)
    r = np.concatenate([np.linspace(1e-3, MAX_RADIUS, 4000), np.geomspace(MAX_RADIUS, 1e6, 500)])
    pixels = np.stack([model.cx_px + r * model.focal_px, np.full_like(r, model.cy_px)], axis=1)
    scale = (lens.distort(pixels)[:, 0] - model.cx_px) / (r * model.focal_px)
    assert scale.min() >= lens.min_scale() - 1e-12
    assert scale.min() <= lens.min_scale() + 1e-3  # and it is the least, not just a bound


class _WholeFrameDetector(RedTargetDetector):
    """The paper's detector on the whole frame: the reference the red boxes must equal."""

    def _red_regions(self, image: np.ndarray) -> list[tuple[int, int, int, int]]:
        return [(0, 0, image.shape[1], image.shape[0])]


def test_one_box_per_red_patch_finds_what_the_whole_frame_does_among_clutter():
    """Field frames of an approach past the car, the sign and the roof (the pad and clutter in
    separate boxes, clutter cut by the frame's edge, boxes merged): every blob the detector
    hands the estimator, and its verdict on the largest, as on the whole frame."""
    motion = RoverMotion(ROVER)
    field = field_camera(FIELD, CAMERA, motion, seed=4, index=0, max_time_s=120.0)
    renderer = CameraRenderer(
        CAMERA, DisturbanceSpec(), ROVER, np.random.default_rng(3), field=field
    )
    fast, whole = RedTargetDetector(), _WholeFrameDetector()
    rng = np.random.default_rng(5)
    several = 0
    for i in range(240):
        t = i / 6.0
        rover = motion.state_at(t)
        behind = rng.uniform(-14.0, 2.0)
        uav = np.asarray(rover.position_m) + np.array([behind, rng.uniform(-6, 6), 0.0])
        uav[2] = rng.uniform(2.0, 16.0)
        attitude = rng.uniform([-0.3, -0.3, -0.4], [0.3, 0.3, 0.4])
        frame = renderer.render(t, uav, *attitude, rover)
        assert frame is not None
        assert fast.detect_candidates(frame) == whole.detect_candidates(frame), f"frame {i}"
        several += len(fast._red_regions(frame.image_bgr)) > 1
        assert fast.detect_with_verdict(frame) == whole.detect_with_verdict(frame), f"frame {i}"
    assert several > 40


def test_blobs_of_equal_area_in_separate_boxes_come_in_the_whole_frames_order():
    """Ties in area are broken by the contours' order: the same across boxes as in one frame."""
    fast, whole = RedTargetDetector(), _WholeFrameDetector()
    rng = np.random.default_rng(2)
    for i in range(200):
        image = np.full((480, 640, 3), (60, 110, 80), np.uint8)
        for _ in range(int(rng.integers(2, 9))):
            centre = (int(rng.integers(10, 630)), int(rng.integers(10, 470)))
            cv2.circle(image, centre, 6, (40, 35, 195), cv2.FILLED)
        frame = CameraFrame(0.0, image, i)
        assert fast.detect_candidates(frame) == whole.detect_candidates(frame), f"image {i}"


def test_a_few_points_through_python_floats_land_on_the_arrays_pixels():
    """The renderer's scalar projection and lens (up to ``_SCALAR_POINTS``) against numpy's,
    in the frame and far outside it (past the lens's ``MAX_RADIUS``), to the bit."""
    model = PinholeCamera.from_spec(CAMERA)
    lens = LensDistortion(FIELD.lens_k1, FIELD.lens_k2, model.focal_px, model.cx_px, model.cy_px)
    rng = np.random.default_rng(9)
    pixels = rng.uniform(-3000.0, 3000.0, (2000, 2))
    scalar = np.array([lens.distort_xy(u, v) for u, v in pixels.tolist()])
    assert np.array_equal(scalar, lens.distort(pixels))
    for field in (None, FieldCamera(lens=lens)):
        renderer = CameraRenderer(
            CAMERA, DisturbanceSpec(), ROVER, np.random.default_rng(0), field=field
        )
        for n in (1, 4, 9, 16):
            points = rng.uniform([-30, -30, 0.05], [30, 30, 40], (n, 3))
            array = points[:, :2] * (model.focal_px / points[:, 2:3]) + (model.cx_px, model.cy_px)
            if field is not None:
                array = lens.distort(array)
            assert np.array_equal(renderer._pixels(points), array)


def _loop_blur_kernel(blur_px: np.ndarray) -> np.ndarray | None:
    """The motion-blur kernel as it was built, one sample at a time."""
    length = math.hypot(float(blur_px[0]), float(blur_px[1]))
    if not length >= MIN_BLUR_PX:
        return None
    if length > MAX_BLUR_PX:
        blur_px = blur_px * (MAX_BLUR_PX / length)
        length = MAX_BLUR_PX
    half = math.ceil(length / 2.0)
    size = 2 * half + 1
    kernel = np.zeros((size, size), np.float32)
    for s in np.linspace(-0.5, 0.5, max(2, math.ceil(length * 4))):
        x = half + s * float(blur_px[0])
        y = half + s * float(blur_px[1])
        x0, y0 = math.floor(x), math.floor(y)
        fx, fy = x - x0, y - y0
        for dx, dy, w in (
            (0, 0, (1 - fx) * (1 - fy)),
            (1, 0, fx * (1 - fy)),
            (0, 1, (1 - fx) * fy),
            (1, 1, fx * fy),
        ):
            if 0 <= x0 + dx < size and 0 <= y0 + dy < size:
                kernel[y0 + dy, x0 + dx] += w
    return kernel / kernel.sum()


def test_the_motion_blur_kernel_is_the_sample_loops_to_the_bit():
    rng = np.random.default_rng(4)
    for i in range(3000):
        smear = rng.normal(0.0, float(rng.choice([0.5, 2.0, 8.0, 50.0])), 2)
        want, got = _loop_blur_kernel(smear), motion_blur_kernel(smear)
        assert (want is None) == (got is None), f"smear {i}"
        assert want is None or np.array_equal(want, got), f"smear {i}"


def test_the_blur_through_its_trimmed_kernel_gives_the_full_kernels_pixels():
    """Smears of every length and direction over regions of every shape, textured and flat,
    the border replicated: the same pixels as the full square kernel gives."""
    rng = np.random.default_rng(6)
    for i in range(1500):
        kernel = motion_blur_kernel(rng.normal(0.0, float(rng.choice([1.0, 3.0, 8.0, 30.0])), 2))
        if kernel is None:
            continue
        shape = (int(rng.integers(1, 90)), int(rng.integers(1, 90)), 3)
        image = rng.integers(0, 256, shape, dtype=np.uint8)
        if i % 2:
            image = cv2.GaussianBlur(image, (0, 0), 2.0)
        want = cv2.filter2D(image, -1, kernel, borderType=cv2.BORDER_REPLICATE)
        got = image.copy()
        apply_blur(got[:, :], kernel)
        assert np.array_equal(got, want), f"smear {i}, kernel {kernel.shape}"


def test_a_blob_undistorted_in_one_call_is_what_the_separate_calls_give():
    intrinsics = CameraIntrinsics(
        focal_px=326.4, principal_px=(322.9, 236.1), k1=FIELD.lens_k1, k2=FIELD.lens_k2
    )
    rng = np.random.default_rng(8)
    for i in range(300):
        centroid = (float(rng.uniform(0, 640)), float(rng.uniform(0, 480)))
        outline = rng.uniform(0, 640, (int(rng.integers(4, 30)), 2)) if i % 3 else None
        sized = bool(i % 2)
        (u, v), scale, undistorted = undistort_detection(intrinsics, centroid, outline, sized)
        assert (u, v) == intrinsics.undistort(*centroid)
        assert scale == (undistortion_area_scale(intrinsics, *centroid) if sized else 1.0)
        if outline is None:
            assert undistorted is None
        else:
            assert np.array_equal(undistorted, intrinsics.undistort_points(outline))


def test_a_polygon_inside_the_rectangle_is_returned_as_the_cut_returns_it():
    rng = np.random.default_rng(3)
    for i in range(500):
        points = rng.uniform(-0.6, 0.6, (int(rng.integers(3, 30)), 2)) * rng.uniform(0.2, 1.5)
        fast = clip_to_rectangle(points, 0.7, 0.5)
        poly = [tuple(p) for p in points.tolist()]
        if (np.abs(points[:, 0]) <= 0.7).all() and (np.abs(points[:, 1]) <= 0.5).all():
            assert np.array_equal(fast, np.array(poly)), f"polygon {i}"
        assert len(fast) >= 3 or not fast.size
