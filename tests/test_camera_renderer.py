"""The emulated camera draws the world where the pinhole model says, with the scenario's noise.

Checks here measure the rendered pixels directly (plain colour thresholds),
not through the companion's detector, so a renderer bug cannot hide behind a
detector bug; ``test_red_target_detector`` runs the two together.
"""

import math

import cv2
import numpy as np
import pytest

from companion.messages import RoverState
from emulator.camera_model import PinholeCamera
from emulator.camera_renderer import (
    GROUND_TEXTURE_PX_PER_M,
    PAD_GREY_BGR,
    SKY_BGR,
    CameraRenderer,
    GroundDisc,
    WorldPolygon,
)
from emulator.scenario import CameraSpec, DisturbanceSpec, RoverSpec, StraightPath

CAMERA = CameraSpec()
ROVER = RoverSpec(path=StraightPath())
MODEL = PinholeCamera.from_spec(CAMERA)
UAV = np.array([0.0, 0.0, 10.0])
LEVEL = (0.0, 0.0, 0.0)


def _renderer(seed=0, disturbance=None, **kwargs):
    disturbance = disturbance or DisturbanceSpec()
    return CameraRenderer(CAMERA, disturbance, ROVER, np.random.default_rng(seed), **kwargs)


def _rover_at_pixel(u, v, uav=UAV, attitude=LEVEL, heading=0.0):
    """The rover placed so its pad centre is seen at pixel (u, v)."""
    ray = MODEL.pixel_ray_world(u, v, MODEL.camera_to_world_rotation(*attitude))
    p = uav + (ROVER.pad_height_m - uav[2]) / ray[2] * ray
    return RoverState(0.0, tuple(p), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), heading, 0.0)


def _project(points, uav=UAV, attitude=LEVEL):
    R_wc = MODEL.camera_to_world_rotation(*attitude)
    pixels, in_front = MODEL.project_world_points(np.asarray(points, float), uav, R_wc)
    assert in_front.all()
    return pixels


def _red_centroid(image):
    b, g, r = (image[..., i].astype(int) for i in range(3))
    mask = ((r > 60) & (r > 2 * np.maximum(g, b))).astype(np.uint8)
    m = cv2.moments(mask, binaryImage=True)
    assert m["m00"] > 0
    return np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])


def _far_rover(uav=UAV, yaw=0.0):
    """A rover 50 m behind the UAV: nothing of it in view."""
    x, y = uav[0] - 50.0 * math.cos(yaw), uav[1] - 50.0 * math.sin(yaw)
    return RoverState(0.0, (x, y, 0.4), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)


def test_pixel_ray_and_projection_are_inverse():
    rng = np.random.default_rng(1)
    for _ in range(50):
        attitude = tuple(rng.uniform(-0.5, 0.5, 3))
        R_wc = MODEL.camera_to_world_rotation(*attitude)
        u, v = rng.uniform(0, 639), rng.uniform(0, 479)
        point = UAV + rng.uniform(1.0, 30.0) * MODEL.pixel_ray_world(u, v, R_wc)
        pixels, in_front = MODEL.project_world_points(point[None, :], UAV, R_wc)
        assert in_front[0]
        assert pixels[0] == pytest.approx([u, v], abs=1e-9)


def test_optical_axis_is_body_forward_pitched_down_by_the_tilt():
    centre = (MODEL.cx_px, MODEL.cy_px)
    ray = MODEL.pixel_ray_world(*centre, MODEL.camera_to_world_rotation(0.0, 0.0, 0.0))
    assert ray == pytest.approx([math.cos(math.pi / 4), 0.0, -math.sin(math.pi / 4)], abs=1e-12)
    # Positive pitch is nose down: the axis drops further; yaw turns it with the body.
    nose_down = MODEL.pixel_ray_world(*centre, MODEL.camera_to_world_rotation(0, 0.1, 0))
    assert math.asin(-nose_down[2]) == pytest.approx(math.pi / 4 + 0.1, abs=1e-12)
    yawed = MODEL.pixel_ray_world(*centre, MODEL.camera_to_world_rotation(0, 0, math.pi / 2))
    assert yawed == pytest.approx([0.0, math.cos(math.pi / 4), -math.sin(math.pi / 4)], abs=1e-12)
    # Image right is body right (−y), image up is towards the horizon.
    right = MODEL.pixel_ray_world(639.0, MODEL.cy_px, MODEL.camera_to_world_rotation(0, 0, 0))
    assert right[1] < 0.0
    top = MODEL.pixel_ray_world(MODEL.cx_px, 0.0, MODEL.camera_to_world_rotation(0, 0, 0))
    assert top[2] > ray[2]


def test_a_world_point_lands_where_the_renderer_drew_it():
    # A red disc on the ground at a known point: its drawn centroid is the point's projection.
    rng = np.random.default_rng(2)
    for _ in range(10):
        u, v = rng.uniform(80, 560), rng.uniform(80, 400)
        ray = MODEL.pixel_ray_world(u, v, MODEL.camera_to_world_rotation(*LEVEL))
        point = UAV - UAV[2] / ray[2] * ray
        renderer = _renderer(distractors=[GroundDisc(tuple(point), 0.4)], sensor_noise_std=0.0)
        frame = renderer.render(0.0, UAV, *LEVEL, _far_rover())
        # Perspective moves a disc's area centroid off its centre by ~(r/d)² · f: < 0.1 px here.
        assert _red_centroid(frame.image_bgr) == pytest.approx([u, v], abs=0.3)


def test_pad_is_drawn_grey_around_a_red_centre_over_the_dark_body():
    rover = _rover_at_pixel(300.0, 260.0, uav=np.array([0.0, 0.0, 4.0]))
    uav = np.array([0.0, 0.0, 4.0])
    frame = _renderer(sensor_noise_std=0.0, gain_std=0.0).render(0.0, uav, *LEVEL, rover)
    image = frame.image_bgr.astype(int)
    x, y, z = rover.position_m

    def colour_at(point):
        u, v = np.rint(_project([point], uav)[0]).astype(int)
        return image[v, u]

    assert colour_at((x, y, z)) == pytest.approx([40, 35, 195], abs=2)
    assert colour_at((x + 0.4, y + 0.4, z)) == pytest.approx(list(PAD_GREY_BGR), abs=2)
    assert colour_at((x - 0.6, y, z)).max() < 70  # the body's top behind the pad
    assert colour_at((x + 3.0, y, 0.0))[1] > colour_at((x + 3.0, y, 0.0))[0]  # ground: green


def test_sky_fills_the_image_above_the_horizon_only():
    attitude = (0.0, -0.5, 0.0)  # nose 29° up: the horizon enters the top of the frame
    frame = _renderer(sensor_noise_std=0.0, gain_std=0.0).render(0.0, UAV, *attitude, _far_rover())
    horizon_v = MODEL.cy_px - MODEL.focal_px * math.tan(MODEL.tilt_rad - 0.5)
    column = frame.image_bgr[:, 320].astype(int)
    sky = np.all(np.abs(column - SKY_BGR) <= 2, axis=1)
    assert sky[: math.floor(horizon_v) - 1].all()
    assert not sky[math.ceil(horizon_v) + 1 :].any()


def test_polygon_reaching_behind_the_camera_is_clipped_not_mirrored():
    # A long dark sheet 2 m below the UAV, extending far behind it: only the rays that
    # really hit it may be dark, the rest of the image is ground.
    sheet = WorldPolygon(((-20, -1, 8), (1, -1, 8), (1, 1, 8), (-20, 1, 8)), (5, 5, 5))
    attitude = (0.0, 0.6, 0.0)
    frame = _renderer(occluders=[sheet], sensor_noise_std=0.0).render(
        0.0, UAV, *attitude, _far_rover()
    )
    R_wc = MODEL.camera_to_world_rotation(*attitude)
    hits = misses = 0
    for v in range(5, 480, 25):
        for u in range(5, 640, 25):
            ray = MODEL.pixel_ray_world(u, v, R_wc)
            t = (8.0 - UAV[2]) / ray[2]
            x, y = UAV[0] + t * ray[0], UAV[1] + t * ray[1]
            inside = t > 0 and -20 < x < 1 and abs(y) < 1
            margin = t > 0 and (abs(x - 1) < 0.05 or abs(abs(y) - 1) < 0.05)
            if margin:
                continue
            dark = frame.image_bgr[v, u].max() < 20
            assert dark == inside, (u, v)
            hits += inside
            misses += not inside
    assert hits > 20 and misses > 20


def test_ground_has_no_saturated_red_anywhere():
    renderer = _renderer(seed=3)
    rng = np.random.default_rng(3)
    for i in range(100):
        uav = np.array([*rng.uniform(-100, 100, 2), rng.uniform(2, 20)])
        attitude = tuple(rng.uniform(-0.4, 0.4, 3))
        frame = renderer.render(i * 0.5, uav, *attitude, _far_rover(uav, attitude[2]))
        ycrcb = cv2.cvtColor(frame.image_bgr, cv2.COLOR_BGR2YCrCb)
        assert ycrcb[..., 1].max() < 155  # well below the red disc's Cr of ≈ 207


def test_background_is_textured_and_slides_with_the_uav():
    renderer = _renderer(sensor_noise_std=0.0, gain_std=0.0)
    a = renderer.render(0.0, UAV, *LEVEL, _far_rover()).image_bgr
    b = renderer.render(0.1, UAV + np.array([1.0, 0.0, 0.0]), *LEVEL, _far_rover()).image_bgr
    assert a[..., 1].std() > 10.0
    # Flying 1 m forward slides the ground texture down the image.
    shift = round(GROUND_TEXTURE_PX_PER_M)
    assert np.array_equal(a[: 480 - shift], b[shift:])
    assert not np.array_equal(a, b)


def test_frame_dropout_rate_matches_its_probability():
    renderer = _renderer(seed=4, disturbance=DisturbanceSpec(frame_dropout=0.25))
    rover = _rover_at_pixel(320.0, 240.0)
    frames = [renderer.render(i / 30, UAV, *LEVEL, rover) for i in range(4000)]
    lost = sum(f is None for f in frames)
    # Binomial: σ = √(0.25 · 0.75 / 4000) ≈ 0.007.
    assert lost / len(frames) == pytest.approx(0.25, abs=0.025)
    # Lost frames leave gaps in the sequence numbers, as a camera's frame counter would.
    assert [f.seq for f in frames if f is not None] == [
        i for i, f in enumerate(frames) if f is not None
    ]
    no_drop = _renderer(seed=4)
    assert all(no_drop.render(i / 30, UAV, *LEVEL, rover) is not None for i in range(200))


def test_pixel_noise_jitters_the_drawn_target_with_the_requested_std():
    rover = _rover_at_pixel(320.0, 240.0, uav=np.array([0.0, 0.0, 5.0]))
    uav = np.array([0.0, 0.0, 5.0])
    true = _project([rover.position_m], uav)[0]
    for noise_px in (0.0, 1.5):
        renderer = _renderer(seed=5, disturbance=DisturbanceSpec(pixel_noise_px=noise_px))
        errors = np.array(
            [
                _red_centroid(renderer.render(i / 30, uav, *LEVEL, rover).image_bgr) - true
                for i in range(400)
            ]
        )
        std = errors.std(axis=0)
        if noise_px == 0.0:
            assert std.max() < 0.15
        else:
            assert std == pytest.approx([noise_px, noise_px], rel=0.15)
        assert np.abs(errors.mean(axis=0)).max() < 0.3


def test_exposure_drifts_slowly():
    renderer = _renderer(seed=6)
    brightness = [
        float(renderer.render(i / 30, UAV, *LEVEL, _far_rover()).image_bgr.mean())
        for i in range(900)
    ]
    steps = np.abs(np.diff(brightness))
    assert np.std(brightness) > 3.0  # it does vary over 30 s ...
    assert steps.max() < 0.1 * np.mean(brightness)  # ... but never jumps frame to frame


def test_same_seed_gives_the_same_frames_and_another_seed_does_not():
    disturbance = DisturbanceSpec(pixel_noise_px=1.0, frame_dropout=0.2)
    rover = _rover_at_pixel(320.0, 240.0)

    def run(seed):
        renderer = _renderer(seed=seed, disturbance=disturbance)
        return [renderer.render(i / 30, UAV, *LEVEL, rover) for i in range(40)]

    a, b, c = run(7), run(7), run(8)
    assert [f is None for f in a] == [f is None for f in b]
    assert all(np.array_equal(x.image_bgr, y.image_bgr) for x, y in zip(a, b, strict=True) if x)
    assert any(
        (x is None) != (y is None) or not np.array_equal(x.image_bgr, y.image_bgr)
        for x, y in zip(a, c, strict=True)
    )


@pytest.mark.parametrize(
    "fills_px",
    [
        [],  # nothing in view: the exposed ground alone
        [[(300, 200), (340, 205), (330, 250), (295, 240)]],  # a small polygon mid-frame
        [[(-50, 400), (700, 380), (660, 530), (-20, 520)], [(100, 100), (140, 100), (120, 90)]],
        [[(0.3, 0.2), (639.6, 0.4), (639.5, 120.7), (0.1, 90.2)]],  # a sky band at the top
    ],
)
def test_exposing_only_the_drawn_box_equals_drawing_into_a_full_copy(fills_px):
    """The renderer exposes the ground straight from the texture and redraws only the polygons'
    box; the frame must be the one drawing everything into a full copy and exposing it gives."""
    renderer = _renderer(seed=3)
    rng_state = renderer._rng.bit_generator.state
    h, w = CAMERA.height_px, CAMERA.width_px
    texture = renderer._texture
    ground = texture[37 : 37 + h, 91 : 91 + w]
    colours = [(40, 35, 195), (150, 150, 150)]
    fills = [
        (np.round(np.array(p, float) * 16).astype(np.int32), colours[i % 2], i % 2 == 0)
        for i, p in enumerate(fills_px)
    ]
    gain = 1.23
    image = renderer._compose(ground, fills, gain)

    renderer._rng.bit_generator.state = rng_state  # the same noise window
    oy, ox = (int(renderer._rng.integers(0, 64)) for _ in range(2))
    reference = ground.copy()
    for points, colour, convex in fills:
        if convex:
            cv2.fillConvexPoly(reference, points, colour, cv2.LINE_AA, 4)
        else:
            cv2.fillPoly(reference, [points], colour, cv2.LINE_AA, 4)
    noise = renderer._noise[oy : oy + h, ox : ox + w]
    cv2.addWeighted(reference, gain, noise, 1.0, -128.0, dst=reference)
    np.testing.assert_array_equal(image, reference)
