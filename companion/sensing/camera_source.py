"""The one camera interface the companion reads, and the registry that picks a backend.

Modelled on python-can's ``BusABC``: the public methods (``open``, ``read``,
``close``) live here once — argument checks, the state machine, the frame
counter, a hard deadline on every read — and each backend implements only
``_open_internal``, ``_read_internal`` and ``_close_internal``. A name in the
``[camera]`` table of the companion's config (``kind = "v4l2"``) selects the
backend through ``CAMERA_BACKENDS``, which also says which keys that backend
reads, so a key that does nothing for the chosen kind is refused instead of
silently ignored.

Timestamps (``CameraFrame.t_s``) are capture times, never arrival times:

- ``picamera2``: libcamera's sensor timestamp (start of exposure), moved
  onto the injected clock by its age;
- live devices (``v4l2``, ``gstreamer``): the injected clock (default
  ``time.monotonic``) read in the capture thread the moment ``grab()``
  returns, before the image is decoded — so it includes the driver's latency
  but not ours;
- recordings (``file``, ``folder``): ``seq / rate_hz`` when ``rate_hz`` is
  set, else the recording's own times (the video's presentation timestamps,
  or the number in each image's file name);
- the emulator stream: the emulator's capture time from the frame header.

``read(timeout_s)`` never waits longer than its timeout: ``None`` means no
frame came in time, and the state says why (``no_frames`` with a reason).
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import importlib
import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from types import TracebackType
from typing import Any, Self

from companion.messages import CameraFrame

__all__ = [
    "CAMERA_BACKENDS",
    "CONFIG_TABLE",
    "CameraBackend",
    "CameraConfig",
    "CameraConfigError",
    "CameraOpenError",
    "CameraSource",
    "CameraState",
    "Clock",
    "open_camera",
]

Clock = Callable[[], float]
"""Seconds on a monotonic timeline; must be safe to call from a capture thread."""

CONFIG_TABLE = "camera"
"""The TOML table the config lives in; error keys are spelled ``camera.<key>``."""

_OVERRUN_GRACE_S = 0.5
"""How long past its timeout a backend's read may run before the base gives up on it."""


class CameraState(enum.Enum):
    """Where a source is in its life; ``CameraSource.state_reason`` says why."""

    OPENING = "opening"  # open() returned, no frame yet
    STREAMING = "streaming"  # the last read() returned a frame
    NO_FRAMES = "no_frames"  # the last read() timed out (device silent, end of file, link down)
    CLOSED = "closed"  # not opened yet, or closed
    FAILED = "failed"  # could not open, or broken in a way retrying will not fix


class CameraOpenError(RuntimeError):
    """A source that cannot start; ``source`` names the device, pipeline, path or address."""

    def __init__(self, source: str, reason: str) -> None:
        self.source = source
        self.reason = reason
        super().__init__(f"cannot open {source}: {reason}")


class CameraConfigError(ValueError):
    """A ``[camera]`` table refused at the edge; ``key`` is the dotted key (``camera.port``).

    The service's config loader prefixes the file name, as the scenario loader
    does, and exits with status 2.
    """

    def __init__(self, key: str, expected: str, got: str | None = None) -> None:
        self.key = key
        self.expected = expected
        self.got = got
        tail = f"expected {expected}" if got is None else f"expected {expected}, got {got}"
        super().__init__(f"key '{key}': {tail}")


@dataclass(frozen=True)
class CameraBackend:
    """Where a backend class lives and which config keys it reads.

    Importing lazily (module path, not the class) keeps OpenCV out of
    processes that never open a camera, and lets a backend module import this
    one without a cycle.
    """

    module: str
    class_name: str
    required: tuple[str, ...] = ()
    optional: tuple[str, ...] = ()


_COMMON_KEYS = ("kind", "open_timeout_s")

CAMERA_BACKENDS: dict[str, CameraBackend] = {
    "v4l2": CameraBackend(
        "companion.sensing.opencv_capture",
        "V4l2Capture",
        required=("device",),
        optional=("rate_hz", "width_px", "height_px", "fourcc"),
    ),
    "gstreamer": CameraBackend(
        "companion.sensing.opencv_capture", "GStreamerCapture", required=("pipeline",)
    ),
    "file": CameraBackend(
        "companion.sensing.opencv_capture",
        "VideoFileCapture",
        required=("path",),
        optional=("rate_hz", "loop", "realtime"),
    ),
    "folder": CameraBackend(
        "companion.sensing.image_folder",
        "ImageFolderSource",
        required=("path",),
        optional=("rate_hz", "loop", "realtime", "filename_time_unit"),
    ),
    "picamera2": CameraBackend(
        "companion.sensing.picamera2_capture",
        "Picamera2Capture",
        optional=("camera_index", "width_px", "height_px", "rate_hz"),
    ),
    "emulator-stream": CameraBackend(
        "companion.sensing.emulator_stream",
        "EmulatorStreamSource",
        optional=("host", "port", "reconnect_min_s", "reconnect_max_s"),
    ),
}
"""kind → backend. Another backend (e.g. a log player) registers by adding an entry."""

FILENAME_TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}


@dataclass(frozen=True)
class CameraConfig:
    """The ``[camera]`` table of the companion's service config.

    Which keys apply depends on ``kind`` (see ``CAMERA_BACKENDS``):

    - ``v4l2``: ``device`` ("/dev/video0", or an index "0"); optional
      ``width_px``, ``height_px``, ``rate_hz`` (requested frame rate) and
      ``fourcc`` ("MJPG", "YUYV") asked of the driver.
    - ``gstreamer``: ``pipeline``, ending in ``appsink``.
    - ``picamera2``: a Raspberry Pi camera module through Picamera2
      (``python3-picamera2`` from apt): ``camera_index`` (0: the first
      camera libcamera lists), ``width_px`` × ``height_px`` (640 × 480) at
      ``rate_hz`` (30).
    - ``file``: ``path`` to a video; ``rate_hz`` overrides its timestamps;
      ``loop`` restarts at the end; ``realtime`` (default true) releases
      frames at their recorded pace, false as fast as they are read.
    - ``folder``: ``path`` to a directory of images; with ``rate_hz`` they are
      taken in natural name order at that rate, without it the last number in
      each file name is its capture time in ``filename_time_unit`` ("s",
      "ms", "us", "ns"); ``loop`` and ``realtime`` as for ``file``.
    - ``emulator-stream``: ``host`` (127.0.0.1) and ``port`` (5600) of the
      emulator's camera server; reconnects with backoff from
      ``reconnect_min_s`` doubling up to ``reconnect_max_s``.

    ``open_timeout_s`` bounds how long opening (or one connection attempt)
    may take, for every kind.
    """

    kind: str
    device: str = ""
    camera_index: int = 0
    pipeline: str = ""
    path: str = ""
    host: str = "127.0.0.1"
    port: int = 5600
    rate_hz: float | None = None
    loop: bool = False
    realtime: bool = True
    width_px: int | None = None
    height_px: int | None = None
    fourcc: str = ""
    filename_time_unit: str = "s"
    open_timeout_s: float = 5.0
    reconnect_min_s: float = 0.05
    reconnect_max_s: float = 2.0

    @classmethod
    def from_table(cls, table: Mapping[str, Any]) -> CameraConfig:
        """Build from a parsed TOML ``[camera]`` table, refusing unknown keys, then validate."""
        known = {f.name for f in fields(cls)}
        for key in table:
            if key not in known:
                raise CameraConfigError(
                    _key(key), f"one of the keys {', '.join(sorted(known))}", repr(key)
                )
        if "kind" not in table:
            raise CameraConfigError(_key("kind"), f"one of {_kinds()} (the key is required)")
        return cls(**table).validate()

    def validate(self) -> Self:
        """Return ``self`` if every key is usable, else raise ``CameraConfigError`` naming it."""
        for name, check in _CHECKS.items():
            problem = check(getattr(self, name))
            if problem is not None:
                raise CameraConfigError(_key(name), problem, repr(getattr(self, name)))
        backend = CAMERA_BACKENDS.get(self.kind)
        if backend is None:
            raise CameraConfigError(_key("kind"), f"one of {_kinds()}", repr(self.kind))
        for name in backend.required:
            if getattr(self, name) in ("", None):
                raise CameraConfigError(_key(name), f"a value: kind '{self.kind}' needs it")
        applies = {*_COMMON_KEYS, *backend.required, *backend.optional}
        for f in fields(self):
            if f.name not in applies and getattr(self, f.name) != f.default:
                raise CameraConfigError(
                    _key(f.name),
                    f"no such key for kind '{self.kind}' (it reads "
                    f"{', '.join(sorted(applies - {'kind'}))})",
                    repr(getattr(self, f.name)),
                )
        if "reconnect_max_s" in applies and self.reconnect_max_s < self.reconnect_min_s:
            raise CameraConfigError(
                _key("reconnect_max_s"),
                f"a number >= reconnect_min_s ({self.reconnect_min_s})",
                repr(self.reconnect_max_s),
            )
        if self.kind == "gstreamer" and "appsink" not in self.pipeline:
            raise CameraConfigError(
                _key("pipeline"), "a GStreamer pipeline ending in appsink", repr(self.pipeline)
            )
        return self


def _key(name: str) -> str:
    return f"{CONFIG_TABLE}.{name}"


def _kinds() -> str:
    return ", ".join(repr(k) for k in CAMERA_BACKENDS)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _string(value: object) -> str | None:
    return None if isinstance(value, str) else "a string"


def _positive(value: object) -> str | None:
    ok = _is_number(value) and math.isfinite(value) and value > 0  # type: ignore[arg-type]
    return None if ok else "a finite number > 0"


def _optional_positive(value: object) -> str | None:
    return None if value is None or _positive(value) is None else "a finite number > 0"


def _optional_size(value: object) -> str | None:
    ok = value is None or (isinstance(value, int) and not isinstance(value, bool) and value > 0)
    return None if ok else "a whole number of pixels > 0"


def _index(value: object) -> str | None:
    ok = isinstance(value, int) and not isinstance(value, bool) and value >= 0
    return None if ok else "a whole number >= 0"


def _port(value: object) -> str | None:
    ok = isinstance(value, int) and not isinstance(value, bool) and 1 <= value <= 65535
    return None if ok else "a whole number in 1..65535"


def _boolean(value: object) -> str | None:
    return None if isinstance(value, bool) else "true or false"


def _fourcc(value: object) -> str | None:
    ok = isinstance(value, str) and (value == "" or (len(value) == 4 and value.isascii()))
    return None if ok else 'four ASCII characters such as "MJPG"'


def _time_unit(value: object) -> str | None:
    return None if value in FILENAME_TIME_UNITS else f"one of {', '.join(FILENAME_TIME_UNITS)}"


def _non_empty_string(value: object) -> str | None:
    return None if isinstance(value, str) and value else "a non-empty string"


_CHECKS: dict[str, Callable[[object], str | None]] = {
    "kind": _string,
    "device": _string,
    "camera_index": _index,
    "pipeline": _string,
    "path": _string,
    "host": _non_empty_string,
    "port": _port,
    "rate_hz": _optional_positive,
    "loop": _boolean,
    "realtime": _boolean,
    "width_px": _optional_size,
    "height_px": _optional_size,
    "fourcc": _fourcc,
    "filename_time_unit": _time_unit,
    "open_timeout_s": _positive,
    "reconnect_min_s": _positive,
    "reconnect_max_s": _positive,
}


class CameraSource(ABC):
    """One camera, whatever is behind it. Open once, read from one task, close once.

    ``async with source:`` opens and closes. ``frames_received`` counts frames
    handed out by ``read``; ``frames_dropped`` counts frames the source had
    but replaced with a newer one before anybody read them (live sources keep
    only the latest, so a slow reader sees fresh images, not a backlog).
    """

    def __init__(self, name: str, clock: Clock = time.monotonic) -> None:
        self.name = name
        self._clock = clock
        self._state = CameraState.CLOSED
        self._state_reason = "not opened yet"
        self._opened = False
        self._closed = False
        self._reading = False
        self._frames_received = 0
        self._frames_dropped = 0
        self._newest: CameraFrame | None = None
        self._wake = asyncio.Event()

    @property
    def state(self) -> CameraState:
        return self._state

    @property
    def state_reason(self) -> str:
        return self._state_reason

    @property
    def frames_received(self) -> int:
        return self._frames_received

    @property
    def frames_dropped(self) -> int:
        return self._frames_dropped

    async def open(self) -> None:
        """Start the source; raises ``CameraOpenError`` (state ``failed``) if it cannot."""
        if self._opened:
            raise RuntimeError(f"{self.name}: open() called twice (a source opens once)")
        self._opened = True
        self._set_state(CameraState.OPENING, "waiting for the first frame")
        try:
            await self._open_internal()
        except CameraOpenError as exc:
            self._set_state(CameraState.FAILED, exc.reason)
            await self._close_internal()
            raise
        except BaseException:
            await self._close_internal()
            raise

    async def read(self, timeout_s: float) -> CameraFrame | None:
        """The next frame, or ``None`` if none came within ``timeout_s`` (then see ``state``)."""
        if not (_is_number(timeout_s) and math.isfinite(timeout_s) and timeout_s >= 0):
            raise ValueError(f"timeout_s must be a finite number >= 0, got {timeout_s!r}")
        if not self._opened or self._closed:
            raise RuntimeError(f"{self.name}: read() on a source that is not open")
        if self._reading:
            raise RuntimeError(f"{self.name}: read() is already waiting in another task")
        self._reading = True
        try:
            try:
                async with asyncio.timeout(timeout_s + _OVERRUN_GRACE_S):
                    frame = await self._read_internal(timeout_s)
            except TimeoutError:
                frame = None
        finally:
            self._reading = False
        if self._closed:
            return None
        if frame is None:
            if self._state is not CameraState.FAILED:
                self._set_state(CameraState.NO_FRAMES, self._no_frame_reason(timeout_s))
            return None
        self._frames_received += 1
        self._set_state(CameraState.STREAMING, "")
        return frame

    async def close(self) -> None:
        """Stop the source and release everything it holds; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._wake.set()  # a read() waiting in another task returns None now
        try:
            if self._opened:
                await self._close_internal()
        finally:
            self._set_state(CameraState.CLOSED, "closed")

    async def __aenter__(self) -> Self:
        await self.open()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()

    def _set_state(self, state: CameraState, reason: str) -> None:
        self._state = state
        self._state_reason = reason

    async def _nap(self, seconds: float) -> None:
        """Sleep up to ``seconds``, waking early on ``_notify`` (a frame came, or close).

        Backends check their conditions, then nap, then check again: all on
        the loop's thread, so no wake-up is lost between the check and the nap.
        """
        self._wake.clear()
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(max(0.0, seconds)):
                await self._wake.wait()

    def _notify(self) -> None:
        """Wake a napping read (call on the loop's thread)."""
        self._wake.set()

    # Live sources keep only the newest frame: a slow reader gets a fresh image, never a
    # backlog, and each frame it missed counts in ``frames_dropped``.

    def _offer_newest(self, frame: CameraFrame) -> None:
        """Make ``frame`` the one the next read returns (call on the loop's thread)."""
        if self._newest is not None:
            self._frames_dropped += 1
        self._newest = frame
        self._notify()

    async def _read_newest(self, timeout_s: float) -> CameraFrame | None:
        """The frame ``_offer_newest`` left, waiting for one up to ``timeout_s``."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not self._closed:
            if self._newest is not None:
                frame, self._newest = self._newest, None
                return frame
            if deadline - loop.time() <= 0.0:
                return None
            await self._nap(deadline - loop.time())
        return None

    def _no_frame_reason(self, timeout_s: float) -> str:
        """Why the last read came back empty; backends that know more say more."""
        return f"no frame from {self.name} within {timeout_s:g} s"

    @abstractmethod
    async def _open_internal(self) -> None:
        """Acquire the device, file or connection; raise ``CameraOpenError`` if impossible."""

    @abstractmethod
    async def _read_internal(self, timeout_s: float) -> CameraFrame | None:
        """Return a frame, or ``None`` once ``timeout_s`` has passed without one."""

    @abstractmethod
    async def _close_internal(self) -> None:
        """Release what ``_open_internal`` acquired, even if it stopped halfway."""


def open_camera(config: CameraConfig, *, clock: Clock = time.monotonic) -> CameraSource:
    """The backend ``config.kind`` names, constructed but not yet opened.

    ``async with open_camera(config) as camera:`` opens it; ``clock`` stamps
    frames from live devices (tests and the emulator inject theirs).
    """
    config.validate()
    backend = CAMERA_BACKENDS[config.kind]
    cls = getattr(importlib.import_module(backend.module), backend.class_name)
    source: CameraSource = cls(config, clock)
    return source
