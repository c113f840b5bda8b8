"""``kind = "folder"``: a directory of still images replayed as a camera.

Recorders and datasets often store frames as numbered images rather than a
video, sometimes with the capture time in the name (``1699999999.123.png``,
``frame_000123456789.png`` in ns). Order and timing:

- with ``rate_hz``: natural name order (``frame_9`` before ``frame_10``),
  ``t_s = seq / rate_hz``;
- without it: the last number in each file name is its capture time in
  ``filename_time_unit``, files are ordered by that time, and two files with
  the same time are refused (a timeline must not go backwards).

With ``loop`` the timeline keeps rising across passes (each pass starts one
median frame period after the last frame), so estimators never see time
jump back. Images are decoded on the source's own thread, one ahead of the
reader; a file OpenCV cannot decode is skipped and counted in
``frames_dropped``.
"""

from __future__ import annotations

import asyncio
import re
import statistics
import time
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

import cv2
import numpy as np

from companion.messages import CameraFrame
from companion.sensing.blocking_worker import BlockingWorker
from companion.sensing.camera_source import (
    FILENAME_TIME_UNITS,
    CameraConfig,
    CameraOpenError,
    CameraSource,
    Clock,
)
from companion.sensing.frame_pacing import RecordedPace

IMAGE_SUFFIXES = frozenset(
    {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm", ".pnm"}
)
_NUMBER = re.compile(r"\d+(?:\.\d+)?")
_CLOSE_TIMEOUT_S = 3.0


@dataclass(frozen=True, slots=True)
class FolderFrame:
    path: Path
    t_s: float  # capture time within one pass (0 for rate-paced folders)


def list_folder_frames(
    folder: Path, description: str, rate_hz: float | None, time_unit: str
) -> list[FolderFrame]:
    """The folder's images in playback order, with their capture times."""
    if not folder.is_dir():
        raise CameraOpenError(description, "no such directory")
    images = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
    if not images:
        raise CameraOpenError(
            description, f"no images ({', '.join(sorted(IMAGE_SUFFIXES))}) in the directory"
        )
    if rate_hz is not None:
        return [FolderFrame(p, 0.0) for p in sorted(images, key=_natural_key)]
    scale = FILENAME_TIME_UNITS[time_unit]
    timed: list[FolderFrame] = []
    for path in images:
        numbers = _NUMBER.findall(path.stem)
        if not numbers:
            raise CameraOpenError(
                description,
                f"'{path.name}' has no number to read a capture time from; set rate_hz",
            )
        timed.append(FolderFrame(path, float(numbers[-1]) * scale))
    timed.sort(key=lambda f: f.t_s)
    for earlier, later in pairwise(timed):
        if later.t_s == earlier.t_s:
            raise CameraOpenError(
                description,
                f"'{earlier.path.name}' and '{later.path.name}' have the same capture time "
                f"{later.t_s:g} s",
            )
    return timed


def _natural_key(path: Path) -> list[int | str]:
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", path.name)]


def _load_image(path: Path) -> np.ndarray | None:
    """The image as BGR, or None if OpenCV cannot decode it (the reader skips it)."""
    try:
        return cv2.imread(str(path), cv2.IMREAD_COLOR)
    except cv2.error:
        return None


class ImageFolderSource(CameraSource):
    """Images from a directory, in order, paced by their capture times when ``realtime``."""

    def __init__(self, config: CameraConfig, clock: Clock = time.monotonic) -> None:
        super().__init__(f"image folder '{config.path}'", clock)
        self.config = config
        self._worker = BlockingWorker(f"camera {self.name}")
        self._pace = RecordedPace() if config.realtime else None
        self._frames: list[FolderFrame] = []
        self._pass_span_s = 0.0  # how far each loop pass shifts the timeline
        self._seq = 0  # next frame to load, counted over all passes
        self._loading: asyncio.Future[np.ndarray | None] | None = None
        self._loading_frame: tuple[int, float] = (0, 0.0)  # (seq, t_s) of what is loading
        self._ended = False

    async def _open_internal(self) -> None:
        cfg = self.config
        self._worker.start()
        try:
            self._frames = await self._worker.run(
                list_folder_frames,
                Path(cfg.path),
                self.name,
                cfg.rate_hz,
                cfg.filename_time_unit,
                timeout_s=cfg.open_timeout_s,
            )
        except TimeoutError:
            raise CameraOpenError(
                self.name, f"listing it took longer than {cfg.open_timeout_s:g} s"
            ) from None
        if cfg.loop and cfg.rate_hz is None:
            if len(self._frames) < 2:
                raise CameraOpenError(self.name, "looping one image needs rate_hz")
            times = [f.t_s for f in self._frames]
            period = statistics.median(b - a for a, b in pairwise(times))
            self._pass_span_s = times[-1] - times[0] + period
        self._start_loading()

    async def _read_internal(self, timeout_s: float) -> CameraFrame | None:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not self._closed:
            if self._loading is None:
                await self._nap(deadline - loop.time())  # the folder has ended
                return None
            loading = self._loading
            if not loading.done():
                if deadline - loop.time() <= 0.0:
                    return None
                try:
                    await asyncio.wait_for(asyncio.shield(loading), deadline - loop.time())
                except TimeoutError:
                    return None
                continue
            seq, t_s = self._loading_frame
            image = loading.result()
            if image is None:
                self._frames_dropped += 1
                self._start_loading()
                continue
            now = loop.time()
            hold = 0.0 if self._pace is None else self._pace.wait_s(t_s, now)
            if hold > 0.0:
                if deadline - now <= 0.0:
                    return None
                await self._nap(min(hold, deadline - now))
                continue
            self._start_loading()
            return CameraFrame(t_s=t_s, image_bgr=image, seq=seq)
        return None

    async def _close_internal(self) -> None:
        if self._loading is not None:
            self._loading.cancel()
            self._loading = None
        await self._worker.stop(_CLOSE_TIMEOUT_S)

    def _no_frame_reason(self, timeout_s: float) -> str:
        if self._ended:
            return f"end of {self.name} after {self._seq} frames"
        return super()._no_frame_reason(timeout_s)

    def _start_loading(self) -> None:
        """Begin decoding the next image (or mark the end); the reader collects it later."""
        count = len(self._frames)
        passes, index = divmod(self._seq, count)
        if passes > 0 and not self.config.loop:
            self._loading = None
            self._ended = True
            return
        entry = self._frames[index]
        if self.config.rate_hz is not None:
            t_s = self._seq / self.config.rate_hz
        else:
            t_s = entry.t_s + passes * self._pass_span_s
        self._loading_frame = (self._seq, t_s)
        self._loading = self._worker.submit(_load_image, entry.path)
        self._seq += 1
