"""``kind = "picamera2"``: a Raspberry Pi camera module (CSI) through Picamera2 and libcamera.

On Raspberry Pi OS (Bookworm, Trixie) CSI cameras run only through libcamera,
and Raspberry Pi's own Python library for it is Picamera2, installed from apt
(``python3-picamera2``, built against the system's libcamera; Raspberry Pi
advise against its PyPI copy). The companion's venv sees it when it is made
with ``--system-site-packages`` from the system's Python (``install.sh
--system-site-packages``); the venv's own numpy and OpenCV still come first.

Written against Picamera2's documented interface (the Picamera2 manual and
its source, 0.3.x): ``Picamera2(camera_num)``, ``create_video_configuration(
main={"size": (w, h), "format": "RGB888"}, controls={"FrameDurationLimits":
(us, us)}, queue=False)``, ``configure``, ``start``, ``capture_request(wait=
seconds)`` → a request with ``make_array("main")``, ``get_metadata()`` and
``release()``, ``cancel_all_and_flush``, ``stop``, ``close``. "RGB888" is
libcamera's name for pixels stored B, G, R: OpenCV's BGR, no conversion.
The tests run it against a stand-in with that interface; no camera here.

Timestamps: libcamera's ``SensorTimestamp`` (start of exposure, ns on
CLOCK_MONOTONIC, the clock Picamera2 itself compares it with), moved onto the
injected clock by its age — closer to the capture than the moment the
request completes.
"""

from __future__ import annotations

import asyncio
import importlib
import logging
import threading
import time
from typing import Any

from companion.messages import CameraFrame
from companion.sensing.blocking_worker import BlockingWorker, post_to_loop
from companion.sensing.camera_source import (
    CameraConfig,
    CameraOpenError,
    CameraSource,
    CameraState,
    Clock,
)

_log = logging.getLogger(__name__)

DEFAULT_SIZE_PX = (640, 480)
DEFAULT_RATE_HZ = 30.0
_CAPTURE_TIMEOUT_S = 1.0
"""How long one capture_request may wait before the camera counts as silent."""
_CLOSE_TIMEOUT_S = 3.0

NO_PICAMERA2 = (
    "Picamera2 is not importable here: install it from apt (sudo apt install "
    "python3-picamera2) and build the venv from the system's python3 with "
    "--system-site-packages (sudo deploy/install.sh --role uav --system-site-packages)"
)


def _import_picamera2() -> Any:
    """The ``picamera2`` module, or ``CameraOpenError`` saying how to get it."""
    try:
        return importlib.import_module("picamera2")
    except ImportError as exc:
        raise CameraOpenError("picamera2", f"{NO_PICAMERA2} ({exc})") from None


class Picamera2Capture(CameraSource):
    """One CSI camera, grabbed continuously on its own thread; the newest frame wins."""

    def __init__(self, config: CameraConfig, clock: Clock = time.monotonic) -> None:
        super().__init__(f"picamera2 camera {config.camera_index}", clock)
        self.config = config
        self._worker = BlockingWorker(f"camera {self.name}")
        self._stop = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._camera: Any = None
        self._trouble: str | None = None
        self._seq = 0

    async def _open_internal(self) -> None:
        module = _import_picamera2()
        self._loop = asyncio.get_running_loop()
        self._worker.start()
        try:
            await self._worker.run(self._open_camera, module, timeout_s=self.config.open_timeout_s)
        except TimeoutError:
            raise CameraOpenError(
                self.name, f"libcamera did not start it within {self.config.open_timeout_s:g} s"
            ) from None
        self._worker.submit(self._capture_loop)

    async def _read_internal(self, timeout_s: float) -> CameraFrame | None:
        return await self._read_newest(timeout_s)

    async def _close_internal(self) -> None:
        self._stop.set()
        if self._worker.alive:
            try:  # queued behind the capture loop, which ends within one capture timeout
                await self._worker.run(self._release_camera, timeout_s=_CLOSE_TIMEOUT_S)
            except (TimeoutError, RuntimeError):
                _log.warning("%s: the camera did not close; left to the process exit", self.name)
        if not await self._worker.stop(_CLOSE_TIMEOUT_S):
            _log.warning("%s: capture thread did not stop; it is left to exit", self.name)
        self._newest = None

    def _no_frame_reason(self, timeout_s: float) -> str:
        return self._trouble or super()._no_frame_reason(timeout_s)

    # --- on the capture thread -------------------------------------------------------

    def _open_camera(self, module: Any) -> None:
        cfg = self.config
        width, height = cfg.width_px or DEFAULT_SIZE_PX[0], cfg.height_px or DEFAULT_SIZE_PX[1]
        period_us = round(1e6 / (cfg.rate_hz or DEFAULT_RATE_HZ))
        try:
            camera = module.Picamera2(cfg.camera_index)
        except Exception as exc:  # IndexError: no such camera; RuntimeError: libcamera refused
            raise CameraOpenError(self.name, f"libcamera could not open it: {exc}") from None
        self._camera = camera
        try:
            settings = camera.create_video_configuration(
                main={"size": (width, height), "format": "RGB888"},
                controls={"FrameDurationLimits": (period_us, period_us)},
                queue=False,
            )
            camera.configure(settings)
            camera.start()
        except Exception as exc:
            reason = f"could not configure {width}x{height}: {exc}"
            raise CameraOpenError(self.name, reason) from None
        _log.info("%s: started %dx%d at %.1f fps", self.name, width, height, 1e6 / period_us)

    def _capture_loop(self) -> None:
        camera = self._camera
        silent = False
        while not self._stop.is_set():
            try:
                request = camera.capture_request(wait=_CAPTURE_TIMEOUT_S)
            except TimeoutError:
                camera.cancel_all_and_flush()  # the timed-out job must not hold a buffer later
                if not silent:
                    self._post(f"{self.name} delivered no frame for {_CAPTURE_TIMEOUT_S:g} s")
                silent = True
                continue
            except Exception as exc:
                self._post(CameraOpenError(self.name, f"capture failed: {exc!r}"))
                return
            silent = False
            try:
                image = request.make_array("main")
                sensor_ns = request.get_metadata().get("SensorTimestamp")
            finally:
                request.release()
            now = self._clock()
            age_s = 0.0 if sensor_ns is None else max(0.0, (time.monotonic_ns() - sensor_ns) * 1e-9)
            self._post(CameraFrame(t_s=now - age_s, image_bgr=image, seq=self._seq))
            self._seq += 1

    def _release_camera(self) -> None:
        camera, self._camera = self._camera, None
        if camera is None:
            return
        try:
            camera.stop()
        finally:
            camera.close()

    def _post(self, item: CameraFrame | str | CameraOpenError) -> None:
        if not post_to_loop(self._loop, self._accept, item):
            self._stop.set()

    # --- back on the event loop --------------------------------------------------------

    def _accept(self, item: CameraFrame | str | CameraOpenError) -> None:
        if isinstance(item, CameraFrame):
            self._trouble = None
            self._offer_newest(item)
            return
        if isinstance(item, str):
            self._trouble = item
        else:
            self._trouble = item.reason
            self._set_state(CameraState.FAILED, item.reason)
        self._notify()
