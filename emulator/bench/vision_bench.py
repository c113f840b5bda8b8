"""The vision figures of ``emulator bench`` (SPEC §6): detection against ArUco, a whole cycle.

Fairness of the ArUco comparison: both detectors get the *same* 640×480
frame, rendered by the emulator from the tracking height, into which an
ArUco marker (4×4, with its white quiet zone) is pasted beside the pad —
so ArUco has a marker to find and the red detector has its disc, and each
must confirm its find (the bench refuses to time a detector that misses).
ArUco is timed through ``cv2.aruco.ArucoDetector.detectMarkers`` on the BGR
frame as a user would call it (it converts to grey itself); the red
detector through ``RedTargetDetector.detect``. The two are interleaved,
repeat by repeat, so a load change on a shared machine hits both.

``cycle_ms`` is one companion control cycle with a fresh frame — detection,
ground fix, Kalman filter, automaton, SDRE controller and attitude mapping
— through the same ``LandingPipeline`` fast mode and the service run.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import cv2
import numpy as np

from companion.estimation.estimator_factory import build_estimator, vision_config
from companion.messages import CameraFrame, LandingFlag, RoverState, VehicleTelemetry
from companion.pipeline import CycleInputs, LandingPipeline, PipelineConfig
from companion.sensing.red_target_detector import RedTargetDetector
from emulator.camera_renderer import CameraRenderer
from emulator.scenario import CameraSpec, DisturbanceSpec, RoverSpec, StraightPath

_MARKER_ID = 7
_MARKER_PX = 48
_QUIET_PX = 8


def _median_ms(fn: Callable[[], object], inner: int) -> float:
    start = time.perf_counter()
    for _ in range(inner):
        fn()
    return (time.perf_counter() - start) / inner * 1e3


def bench_frames(count: int = 8) -> list[CameraFrame]:
    """Frames from 10 m up, 8 m behind a rover at 2 m/s, as the tracking phase sees it."""
    renderer = CameraRenderer(
        CameraSpec(), DisturbanceSpec(), RoverSpec(path=StraightPath()), np.random.default_rng(0)
    )
    frames = []
    for i in range(count):
        t = i / 30.0
        rover = RoverState(t, (2.0 * t, 0.0, 0.4), (2.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
        frame = renderer.render(t, (2.0 * t - 8.0, 0.2 * i, 10.0), 0.0, 0.02, 0.0, rover)
        assert frame is not None
        frames.append(frame)
    return frames


def with_aruco_marker(frame: CameraFrame) -> CameraFrame:
    """The frame with a white-bordered ArUco marker pasted left of centre."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    marker = cv2.aruco.generateImageMarker(dictionary, _MARKER_ID, _MARKER_PX)
    image = frame.image_bgr.copy()
    size = _MARKER_PX + 2 * _QUIET_PX
    y0, x0 = 300, 120
    image[y0 : y0 + size, x0 : x0 + size] = 255
    y1, x1 = y0 + _QUIET_PX, x0 + _QUIET_PX
    image[y1 : y1 + _MARKER_PX, x1 : x1 + _MARKER_PX] = marker[..., None]
    return CameraFrame(frame.t_s, image, frame.seq)


def bench_detection(repeats: int = 7, inner: int = 60) -> dict[str, float]:
    frames = [with_aruco_marker(f) for f in bench_frames(4)]
    red = RedTargetDetector()
    aruco = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), cv2.aruco.DetectorParameters()
    )
    for frame in frames:
        if not red.detect(frame).found:
            raise RuntimeError("bench frame: the red detector does not find the pad")
        _, ids, _ = aruco.detectMarkers(frame.image_bgr)
        if ids is None or _MARKER_ID not in ids.ravel():
            raise RuntimeError("bench frame: ArUco does not find its marker")
    index = iter(range(10**12))

    def red_step() -> None:
        red.detect(frames[next(index) % len(frames)])

    def aruco_step() -> None:
        aruco.detectMarkers(frames[next(index) % len(frames)].image_bgr)

    red_ms, aruco_ms = [], []
    for _ in range(repeats):
        red_ms.append(_median_ms(red_step, inner))
        aruco_ms.append(_median_ms(aruco_step, inner))
    detect, ar = statistics.median(red_ms), statistics.median(aruco_ms)
    return {"detect_ms": detect, "aruco_ms": ar, "detect_vs_aruco": ar / detect}


def bench_cycle(repeats: int = 5) -> dict[str, float]:
    """Median wall time of a pipeline cycle that has a fresh frame to process."""
    frames = bench_frames(30)
    config = PipelineConfig(
        uav_id=1,
        vision=vision_config(
            width_px=640,
            height_px=480,
            hfov_deg=90.0,
            tilt_deg=45.0,
            pad_height_m=0.4,
            pixel_noise_px=1.0,
        ),
    )
    flag = LandingFlag(0.0, True, 1, (1,), 1)
    samples = []
    for _ in range(repeats):
        pipeline = LandingPipeline(config, build_estimator("vision", config))
        times = []
        for i, frame in enumerate(frames):
            t = frame.t_s + 0.01
            telemetry = VehicleTelemetry(
                t, (2.0 * t - 8.0, 0.2 * i, 10.0), (2.0, 0.0, 0.0), 0.0, 0.02, 0.0
            )
            start = time.perf_counter()
            pipeline.step(CycleInputs(telemetry=telemetry, flag=flag, frame=frame))
            times.append(time.perf_counter() - start)
        samples.append(statistics.median(times[5:]) * 1e3)  # past the filter's start-up
    return {"cycle_ms": statistics.median(samples), "frame_period_ms": 1e3 / 30.0}
