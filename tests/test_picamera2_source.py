"""``kind = "picamera2"`` against Picamera2's documented interface (no CSI camera here).

Picamera2 needs libcamera and a Raspberry Pi camera, neither of which this
machine has, so these tests install a stand-in ``picamera2`` module that
implements the part of the interface the backend uses, as Picamera2's manual
and source (0.3.x) define it: ``Picamera2(camera_num)`` (IndexError for a
camera libcamera does not list), ``create_video_configuration(main=...,
controls=..., queue=...)``, ``configure``, ``start``, ``capture_request(wait=
seconds)`` (TimeoutError when no frame comes), requests with ``make_array``,
``get_metadata`` (``SensorTimestamp`` in ns on CLOCK_MONOTONIC) and
``release``, ``cancel_all_and_flush``, ``stop``, ``close``. The stand-in lays
out pixels as the asked format says ("RGB888" is stored B, G, R), so a backend
that asked for the wrong format would hand the detector a blue pad.
docs/raspberry-pi.md marks this source as tested this way.
"""

from __future__ import annotations

import asyncio
import sys
import threading
import time
import tomllib
import types
from typing import ClassVar

import cv2
import numpy as np
import pytest

from companion.messages import CameraFrame
from companion.sensing.camera_source import (
    CameraConfig,
    CameraConfigError,
    CameraOpenError,
    CameraState,
    open_camera,
)
from companion.sensing.picamera2_capture import Picamera2Capture
from companion.sensing.red_target_detector import RedTargetDetector

W, H = 160, 120
EXPOSURE_AGE_S = 0.02  # how long before completion the stand-in's exposure started


def _scene_rgb() -> np.ndarray:
    """Grey ground with a red pad, in R, G, B order (what the sensor sees)."""
    rgb = np.full((H, W, 3), 90, np.uint8)
    cv2.circle(rgb, (W // 2, H // 2), 18, (220, 25, 30), -1)
    return rgb


def _layout(rgb: np.ndarray, fmt: str) -> np.ndarray:
    """Memory order of libcamera's formats (Picamera2 manual, appendix on pixel formats)."""
    if fmt == "RGB888":
        return np.ascontiguousarray(rgb[..., ::-1])  # stored B, G, R
    if fmt == "BGR888":
        return rgb.copy()  # stored R, G, B
    if fmt == "XBGR8888":
        return np.dstack([rgb, np.full((H, W), 255, np.uint8)])  # R, G, B, A
    raise ValueError(fmt)


class StandInRequest:
    def __init__(self, camera: StandInPicamera2, image: np.ndarray, sensor_ns: int) -> None:
        self._camera = camera
        self._image = image
        self._metadata = {"SensorTimestamp": sensor_ns, "ExposureTime": 8000}
        self.released = False

    def make_array(self, name: str) -> np.ndarray:
        assert name == "main" and not self.released
        return self._image.copy()

    def get_metadata(self) -> dict[str, int]:
        assert not self.released
        return dict(self._metadata)

    def release(self) -> None:
        assert not self.released, "a request released twice"
        self.released = True
        self._camera.outstanding -= 1


class StandInPicamera2:
    """One camera behind libcamera, delivering the scene at the configured frame period."""

    cameras = 1
    instances: ClassVar[list[StandInPicamera2]] = []

    def __init__(self, camera_num: int = 0) -> None:
        if camera_num >= self.cameras:
            raise IndexError("list index out of range")  # global_camera_info()[camera_num]
        self.camera_num = camera_num
        self.config: dict | None = None
        self.started = False
        self.closed = False
        self.stopped = 0
        self.flushes = 0
        self.outstanding = 0
        self.silent = threading.Event()
        self.delivered = 0
        self.instances.append(self)

    def create_video_configuration(self, main=None, controls=None, queue=True, **_):
        return {"main": dict(main or {}), "controls": dict(controls or {}), "queue": queue}

    def configure(self, config: dict) -> None:
        assert not self.started
        self.config = config

    def start(self) -> None:
        assert self.config is not None, "start() before configure()"
        self.started = True

    def capture_request(self, wait=None):
        assert self.started and not self.closed
        period_s = self.config["controls"]["FrameDurationLimits"][0] * 1e-6
        deadline = time.monotonic() + (wait if isinstance(wait, int | float) else 1e9)
        while self.silent.is_set():
            if time.monotonic() >= deadline:
                raise TimeoutError()  # what Job.get_result(timeout) raises
            time.sleep(0.005)
        time.sleep(period_s)
        self.outstanding += 1
        self.delivered += 1
        fmt = self.config["main"]["format"]
        sensor_ns = time.monotonic_ns() - round(EXPOSURE_AGE_S * 1e9)
        return StandInRequest(self, _layout(_scene_rgb(), fmt), sensor_ns)

    def cancel_all_and_flush(self) -> None:
        self.flushes += 1

    def stop(self) -> None:
        self.stopped += 1
        self.started = False

    def close(self) -> None:
        assert not self.closed
        self.closed = True


@pytest.fixture
def picamera2(monkeypatch):
    module = types.ModuleType("picamera2")
    StandInPicamera2.instances = []
    StandInPicamera2.cameras = 1
    module.Picamera2 = StandInPicamera2
    monkeypatch.setitem(sys.modules, "picamera2", module)
    return StandInPicamera2


def _config(**keys) -> CameraConfig:
    return CameraConfig.from_table({"kind": "picamera2", **keys})


def _assert_nothing_left(threads_before):
    assert asyncio.all_tasks() == {asyncio.current_task()}
    assert set(threading.enumerate()) == threads_before


def test_the_picamera2_table_selects_the_backend_and_refuses_other_kinds_keys():
    table = tomllib.loads('[camera]\nkind = "picamera2"\ncamera_index = 0\nrate_hz = 30\n')
    assert type(open_camera(CameraConfig.from_table(table["camera"]))) is Picamera2Capture
    for bad, key in (
        ({"camera_index": -1}, "camera.camera_index"),
        ({"camera_index": True}, "camera.camera_index"),
        ({"device": "/dev/video0"}, "camera.device"),
        ({"fourcc": "MJPG"}, "camera.fourcc"),
    ):
        with pytest.raises(CameraConfigError) as caught:
            _config(**bad)
        assert caught.value.key == key


@pytest.mark.asyncio
async def test_frames_arrive_as_bgr_with_sensor_timestamps_and_the_camera_closes(picamera2):
    threads = set(threading.enumerate())
    config = _config(camera_index=0, width_px=W, height_px=H, rate_hz=100.0)
    async with open_camera(config) as camera:
        frames: list[CameraFrame] = []
        while len(frames) < 5:
            frame = await camera.read(1.0)
            assert frame is not None, camera.state_reason
            frames.append(frame)
            assert frame.t_s <= time.monotonic() - EXPOSURE_AGE_S + 1e-3
        assert camera.state is CameraState.STREAMING
    stand_in = picamera2.instances[0]
    assert stand_in.config == {
        "main": {"size": (W, H), "format": "RGB888"},
        "controls": {"FrameDurationLimits": (10000, 10000)},
        "queue": False,
    }
    assert [f.seq for f in frames] == sorted({f.seq for f in frames})
    assert all(f.image_bgr.shape == (H, W, 3) for f in frames)
    found = RedTargetDetector().detect(frames[-1])
    assert found.found, "the pad must be red in the frame the pipeline gets (BGR order)"
    assert stand_in.stopped == 1 and stand_in.closed
    assert stand_in.outstanding == 0, "every request goes back to libcamera"
    assert camera.state is CameraState.CLOSED
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_a_slow_reader_gets_the_newest_frame_and_the_rest_count_as_dropped(picamera2):
    async with open_camera(_config(width_px=W, height_px=H, rate_hz=100.0)) as camera:
        first = await camera.read(1.0)
        await asyncio.sleep(0.2)  # about 20 frames come in meanwhile
        newest = await camera.read(1.0)
        assert first is not None and newest is not None
        assert newest.seq - first.seq >= 5
        assert camera.frames_dropped >= 4


@pytest.mark.asyncio
async def test_a_silent_camera_reads_none_with_the_reason_then_recovers(picamera2):
    async with open_camera(_config(width_px=W, height_px=H, rate_hz=100.0)) as camera:
        assert await camera.read(1.0) is not None
        stand_in = picamera2.instances[0]
        stand_in.silent.set()
        await asyncio.sleep(0.05)
        while await camera.read(0.1) is not None:  # what was in flight
            pass
        assert await camera.read(1.3) is None
        assert camera.state is CameraState.NO_FRAMES
        assert "delivered no frame" in camera.state_reason
        assert stand_in.flushes >= 1, "a timed-out capture job is flushed"
        stand_in.silent.clear()
        assert await camera.read(1.5) is not None
        assert camera.state is CameraState.STREAMING


@pytest.mark.asyncio
async def test_without_picamera2_opening_fails_saying_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "picamera2", None)  # import picamera2 -> ImportError
    camera = open_camera(_config())
    with pytest.raises(CameraOpenError) as caught:
        await camera.open()
    assert "python3-picamera2" in caught.value.reason
    assert "--system-site-packages" in caught.value.reason
    assert camera.state is CameraState.FAILED
    await camera.close()


@pytest.mark.asyncio
async def test_a_camera_index_libcamera_does_not_list_fails_to_open(picamera2):
    threads = set(threading.enumerate())
    camera = open_camera(_config(camera_index=1))
    with pytest.raises(CameraOpenError, match="libcamera could not open it"):
        await camera.open()
    assert camera.state is CameraState.FAILED
    await camera.close()
    _assert_nothing_left(threads)
