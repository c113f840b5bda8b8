"""Camera sources behind ``cv2.VideoCapture``: V4L2 devices, GStreamer pipelines, video files.

The capture object lives on one dedicated thread (``BlockingWorker``) from
open to release: ``grab()`` blocks for a frame period, and OpenCV capture
objects must not be touched from two threads. That thread grabs in a loop and
hands frames to the event loop with ``call_soon_threadsafe``.

Two ways of handing them over, because the sources differ in what a late
frame is worth:

- live (V4L2, GStreamer): grab continuously and keep only the newest frame,
  so the driver's queue never fills with stale images and a slow reader gets
  the freshest one (``frames_dropped`` counts the rest). Timestamp: the
  injected clock, read the moment ``grab()`` returns.
- recorded (file): read ahead at most ``_READ_AHEAD`` frames and wait for the
  reader, so every frame is delivered exactly once, in order. Timestamp:
  ``seq / rate_hz`` if set, else the file's own presentation time.

When frames stop (a device goes quiet, a file ends) ``read`` returns ``None``
after its timeout and the state becomes ``no_frames`` with the reason.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import os
import threading
import time
from dataclasses import dataclass

import cv2

from companion.messages import CameraFrame
from companion.sensing.blocking_worker import BlockingWorker, post_to_loop
from companion.sensing.camera_source import (
    CameraConfig,
    CameraOpenError,
    CameraSource,
    CameraState,
    Clock,
)
from companion.sensing.frame_pacing import RecordedPace

_log = logging.getLogger(__name__)

_READ_AHEAD = 2
"""Recorded frames decoded before the reader asks: enough to hide decode time, no backlog."""
_GRAB_RETRY_S = 0.02
"""Pause between failed grabs on a live device, so a dead one does not spin a core."""
_CREDIT_POLL_S = 0.1
"""How often a recorded source's thread, waiting for the reader, checks for close."""
_CLOSE_TIMEOUT_S = 3.0
"""How long close waits for a grab in progress (V4L2's own select timeout is longer)."""

_NO_GSTREAMER = (
    "this OpenCV build has no GStreamer support (cv2.videoio_registry.hasBackend"
    "(cv2.CAP_GSTREAMER) is False; the opencv-python wheels on PyPI are built without it). "
    "Use an OpenCV built with GStreamer (e.g. Raspberry Pi OS's python3-opencv) or a "
    'V4L2 device (kind = "v4l2")'
)


@dataclass(frozen=True)
class CaptureSpec:
    """What to give ``cv2.VideoCapture`` and how to treat what comes out of it."""

    description: str  # names the source in every error and state reason
    target: str | int
    api: int  # cv2.CAP_V4L2, cv2.CAP_GSTREAMER, cv2.CAP_FFMPEG, ...
    live: bool
    must_exist: str = ""  # a path that must exist before OpenCV is asked
    properties: tuple[tuple[int, float], ...] = ()  # cap.set() after opening
    rate_hz: float | None = None  # recorded only: t_s = seq / rate_hz
    loop: bool = False
    realtime: bool = True
    open_timeout_s: float = 5.0


@dataclass(frozen=True)
class _Trouble:
    reason: str


@dataclass(frozen=True)
class _End:
    reason: str
    failed: bool = False


class OpenCVCapture(CameraSource):
    """A ``cv2.VideoCapture`` read on its own thread, live or recorded as ``spec`` says."""

    def __init__(self, spec: CaptureSpec, clock: Clock = time.monotonic) -> None:
        super().__init__(spec.description, clock)
        self.spec = spec
        self._worker = BlockingWorker(f"camera {spec.description}")
        self._frames: collections.deque[CameraFrame] = collections.deque()
        self._credits = threading.Semaphore(_READ_AHEAD)
        self._stop = threading.Event()
        self._pace = RecordedPace() if (spec.realtime and not spec.live) else None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._trouble: str | None = None
        self._end: _End | None = None
        self._grabbed = 0
        self._capture = cv2.VideoCapture()  # unopened until the thread takes the real one

    async def _open_internal(self) -> None:
        if not cv2.videoio_registry.hasBackend(self.spec.api):
            raise CameraOpenError(self.name, self._missing_backend())
        self._loop = asyncio.get_running_loop()
        self._worker.start()
        try:
            capture = await self._worker.run(self._open_capture, timeout_s=self.spec.open_timeout_s)
        except TimeoutError:
            raise CameraOpenError(
                self.name, f"OpenCV did not open it within {self.spec.open_timeout_s:g} s"
            ) from None
        self._worker.submit(self._grab_loop, capture)

    async def _read_internal(self, timeout_s: float) -> CameraFrame | None:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not self._closed:
            now = loop.time()
            if self._frames:
                hold = 0.0 if self._pace is None else self._pace.wait_s(self._frames[0].t_s, now)
                if hold <= 0.0:
                    frame = self._frames.popleft()
                    if not self.spec.live:
                        self._credits.release()
                    return frame
                if deadline - now <= 0.0:
                    return None
                await self._nap(min(hold, deadline - now))
                continue
            if deadline - now <= 0.0:
                return None
            await self._nap(deadline - now)
        return None

    async def _close_internal(self) -> None:
        self._stop.set()
        self._credits.release()
        if not await self._worker.stop(_CLOSE_TIMEOUT_S):
            _log.warning("%s: capture thread did not stop; it is left to exit", self.name)
        self._frames.clear()

    def _no_frame_reason(self, timeout_s: float) -> str:
        if self._end is not None:
            return self._end.reason
        if self._trouble is not None:
            return self._trouble
        return super()._no_frame_reason(timeout_s)

    def _missing_backend(self) -> str:
        if self.spec.api == cv2.CAP_GSTREAMER:
            return _NO_GSTREAMER
        name = cv2.videoio_registry.getBackendName(self.spec.api)
        return f"this OpenCV build has no {name} capture backend"

    # --- on the capture thread -------------------------------------------------------

    def _open_capture(self) -> cv2.VideoCapture:
        spec = self.spec
        if spec.must_exist and not os.path.exists(spec.must_exist):
            raise CameraOpenError(self.name, "no such file or device")
        capture = cv2.VideoCapture(spec.target, spec.api)
        if not capture.isOpened():
            capture.release()
            backend = cv2.videoio_registry.getBackendName(spec.api)
            raise CameraOpenError(self.name, f"OpenCV's {backend} backend could not open it")
        for prop, value in spec.properties:
            capture.set(prop, value)
        if not spec.live and spec.rate_hz is None and capture.get(cv2.CAP_PROP_FPS) <= 0:
            capture.release()
            raise CameraOpenError(self.name, "the file has no frame rate; set rate_hz")
        _log.info(
            "%s: opened %dx%d at %.1f fps",
            self.name,
            capture.get(cv2.CAP_PROP_FRAME_WIDTH),
            capture.get(cv2.CAP_PROP_FRAME_HEIGHT),
            capture.get(cv2.CAP_PROP_FPS),
        )
        return capture

    def _grab_loop(self, capture: cv2.VideoCapture) -> None:
        self._capture = capture  # touched only on this thread; a looping file replaces it
        try:
            if self.spec.live:
                self._grab_live()
            else:
                self._grab_recorded()
        except Exception as exc:
            self._post(_End(f"{self.name}: capture failed: {exc!r}", failed=True))
        finally:
            self._capture.release()

    def _grab_live(self) -> None:
        failing = False
        while not self._stop.is_set():
            ok = self._capture.grab()
            t_s = self._clock()  # capture time: the grab just returned
            ok = ok and self._deliver(t_s)
            if not ok:
                if not failing:
                    self._post(_Trouble(f"{self.name} stopped delivering frames (grab failed)"))
                failing = True
                self._stop.wait(_GRAB_RETRY_S)
                continue
            failing = False

    def _grab_recorded(self) -> None:
        offset_s = 0.0
        last_t_s: float | None = None
        period_s = 1.0 / (self.spec.rate_hz or self._capture.get(cv2.CAP_PROP_FPS))
        in_pass = 0
        while not self._stop.is_set():
            if not self._credits.acquire(timeout=_CREDIT_POLL_S):
                continue
            if self._stop.is_set():
                return
            if self._capture.grab():
                if self.spec.rate_hz is not None:
                    t_s = self._grabbed / self.spec.rate_hz
                else:
                    t_s = offset_s + self._capture.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
                if self._deliver(t_s):
                    last_t_s = t_s
                else:
                    self._credits.release()
                in_pass += 1
                continue
            self._credits.release()
            if not (self.spec.loop and in_pass > 0):
                self._post(_End(f"end of {self.name} after {self._grabbed} frames"))
                return
            self._capture.release()
            self._capture = self._open_capture()
            offset_s = (last_t_s if last_t_s is not None else offset_s) + period_s
            in_pass = 0

    def _deliver(self, t_s: float) -> bool:
        seq = self._grabbed
        self._grabbed += 1
        ok, image = self._capture.retrieve()
        if not ok or image is None:
            return False
        self._post(CameraFrame(t_s=t_s, image_bgr=image, seq=seq))
        return True

    def _post(self, item: CameraFrame | _Trouble | _End) -> None:
        if not post_to_loop(self._loop, self._accept, item):
            self._stop.set()

    # --- back on the event loop --------------------------------------------------------

    def _accept(self, item: CameraFrame | _Trouble | _End) -> None:
        if isinstance(item, CameraFrame):
            if self.spec.live and self._frames:
                self._frames.clear()
                self._frames_dropped += 1
            self._frames.append(item)
            self._trouble = None
        elif isinstance(item, _Trouble):
            self._trouble = item.reason
        else:
            self._end = item
            if item.failed:
                self._set_state(CameraState.FAILED, item.reason)
        self._notify()


class V4l2Capture(OpenCVCapture):
    """``kind = "v4l2"``: a V4L2 device by path (/dev/video0) or index ("0")."""

    def __init__(self, config: CameraConfig, clock: Clock = time.monotonic) -> None:
        device = config.device
        properties: list[tuple[int, float]] = []
        if config.fourcc:
            properties.append((cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*config.fourcc)))
        if config.width_px is not None:
            properties.append((cv2.CAP_PROP_FRAME_WIDTH, config.width_px))
        if config.height_px is not None:
            properties.append((cv2.CAP_PROP_FRAME_HEIGHT, config.height_px))
        if config.rate_hz is not None:
            properties.append((cv2.CAP_PROP_FPS, config.rate_hz))
        super().__init__(
            CaptureSpec(
                description=f"v4l2 device '{device}'",
                target=int(device) if device.isdigit() else device,
                api=cv2.CAP_V4L2,
                live=True,
                must_exist="" if device.isdigit() else device,
                properties=tuple(properties),
                open_timeout_s=config.open_timeout_s,
            ),
            clock,
        )


class GStreamerCapture(OpenCVCapture):
    """``kind = "gstreamer"``: a pipeline string ending in appsink (e.g. libcamerasrc on a Pi)."""

    def __init__(self, config: CameraConfig, clock: Clock = time.monotonic) -> None:
        super().__init__(
            CaptureSpec(
                description=f"gstreamer pipeline '{config.pipeline}'",
                target=config.pipeline,
                api=cv2.CAP_GSTREAMER,
                live=True,
                open_timeout_s=config.open_timeout_s,
            ),
            clock,
        )


class VideoFileCapture(OpenCVCapture):
    """``kind = "file"``: a recorded video, decoded by OpenCV's FFmpeg backend."""

    def __init__(self, config: CameraConfig, clock: Clock = time.monotonic) -> None:
        super().__init__(
            CaptureSpec(
                description=f"video file '{config.path}'",
                target=config.path,
                api=cv2.CAP_FFMPEG,
                live=False,
                must_exist=config.path,
                rate_hz=config.rate_hz,
                loop=config.loop,
                realtime=config.realtime,
                open_timeout_s=config.open_timeout_s,
            ),
            clock,
        )
