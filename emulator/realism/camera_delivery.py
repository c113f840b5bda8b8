"""Capture-to-delivery latency of a camera pipeline, and the timestamp the companion gets.

A Pi camera frame reaches the application tens of milliseconds after its
exposure (sensor readout, ISP, the V4L2/libcamera queue); the delay jitters
from frame to frame. ``FrameDelivery`` holds each rendered frame until its
delivery time — capture + ``camera_latency_s`` + N(0, jitter²), never
before an earlier frame (a pipeline does not reorder) and never less than
half the nominal latency — and hands the companion the newest delivered
frame, as a camera source with a one-frame buffer does.

The companion's frame is stamped with its **arrival** time, as
``companion.sensing``'s live sources stamp it (the clock read when ``grab()``
returns): a companion that wants the capture time must subtract its camera's
latency itself, knowing only its nominal value, never a frame's jitter.
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace

from companion.messages import CameraFrame
from emulator.realism.seeding import model_rng
from emulator.realism.spec import RealismSpec


class FrameDelivery:
    """Delays frames by the profile's latency; ``latencies_s`` records each delivered delay."""

    def __init__(self, spec: RealismSpec, seed: int, index: int = 0) -> None:
        self.latency_s = spec.camera_latency_s
        self.jitter_s = spec.camera_latency_jitter_s
        self._rng = model_rng(seed, "camera-latency", index)
        self._queue: deque[tuple[float, CameraFrame]] = deque()
        self._last_delivery_s = -1.0
        self.latencies_s: list[float] = []

    @property
    def active(self) -> bool:
        return self.latency_s > 0.0 or self.jitter_s > 0.0

    @property
    def next_delivery_s(self) -> float | None:
        """When the oldest frame in the pipeline arrives (None: empty); hil sleeps until then."""
        return self._queue[0][0] if self._queue else None

    def push(self, frame: CameraFrame) -> None:
        """A frame just captured (``frame.t_s`` is its true capture time)."""
        delay = self.latency_s
        if self.jitter_s > 0.0:
            delay = max(0.5 * self.latency_s, delay + float(self._rng.normal(0.0, self.jitter_s)))
        delivery = max(frame.t_s + delay, self._last_delivery_s)
        self._last_delivery_s = delivery
        self._queue.append((delivery, frame))

    def take(self, now_s: float) -> CameraFrame | None:
        """The newest frame delivered by ``now_s`` (older ones are dropped), stamped on arrival."""
        newest: tuple[float, CameraFrame] | None = None
        while self._queue and self._queue[0][0] <= now_s + 1e-9:
            newest = self._queue.popleft()
        if newest is None:
            return None
        delivery, frame = newest
        self.latencies_s.append(delivery - frame.t_s)
        return replace(frame, t_s=delivery)
