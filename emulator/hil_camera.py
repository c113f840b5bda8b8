"""hil's camera for one UAV: what it sees, rendered at its frame rate, served to the companion.

The companion reads this stream exactly as it reads a camera on the
vehicle (``kind = "emulator-stream"``), so everything the field profile does
to a camera happens here, before the socket:

* the picture itself — ``CameraRenderer`` with the field camera of the
  UAV's ``UavRealism`` (true lens, blur, exposure steps, shadow, glare,
  clutter, photographs), the same renderer fast mode uses;
* the camera pipeline's capture-to-delivery latency — the same
  ``FrameDelivery`` as fast mode: a frame is published only when its
  delivery time has come, stamped with that time (a live camera source
  stamps frames on arrival), so the companion must allow for the latency
  from its configured nominal value, as on a vehicle.

Camera faults (SPEC §5.5) act at the shutter: a frozen camera re-sends its
last buffer (through the same pipeline), a stopped one sends nothing.
Frames are stamped on CLOCK_MONOTONIC, the clock every process on the
machine shares; the companion converts to its own.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

from companion.messages import CameraFrame, RoverState
from emulator.camera_renderer import CameraRenderer
from emulator.camera_stream import CameraStreamServer
from emulator.quadrotor import QuadrotorState
from emulator.realism.camera_delivery import FrameDelivery

HOST = "127.0.0.1"


class HilCamera:
    """One UAV's camera stream server, fed by ``run`` until cancelled."""

    def __init__(
        self,
        renderer: CameraRenderer,
        rate_hz: float,
        condition: Callable[[], str],
        delivery: FrameDelivery | None = None,
    ) -> None:
        self.renderer = renderer
        self.period_s = 1.0 / rate_hz
        self.condition = condition  # "ok" | "frozen" | "stopped" (the [faults] camera now)
        self.delivery = delivery if delivery is not None and delivery.active else None
        self.server = CameraStreamServer(HOST, 0)
        self.last_frame: CameraFrame | None = None
        self.published = 0

    @property
    def port(self) -> int:
        return self.server.port

    async def start(self) -> None:
        await self.server.start()

    async def stop(self) -> None:
        await self.server.stop()

    def _shutter(
        self, now_s: float, state: QuadrotorState, rover: RoverState
    ) -> CameraFrame | None:
        """The frame captured now (None: dropped, or the camera is stopped)."""
        condition = self.condition()
        if condition == "frozen" and self.last_frame is not None:
            last = self.last_frame  # the same pixels, a fresh stamp
            return CameraFrame(now_s, last.image_bgr, last.seq)
        if condition != "ok":
            return None
        frame = self.renderer.render(
            now_s, state.position_m, state.roll_rad, state.pitch_rad, state.yaw_rad, rover
        )
        if frame is not None:
            self.last_frame = frame
        return frame

    def _publish(self, frame: CameraFrame) -> None:
        self.server.publish(frame)
        self.published += 1

    async def run(
        self,
        state: Callable[[], QuadrotorState],
        rover: Callable[[], RoverState],
    ) -> None:
        """Capture at the frame rate; publish each frame when the camera pipeline delivers it."""
        next_capture = time.monotonic()
        while True:
            now = time.monotonic()
            if now >= next_capture:
                frame = self._shutter(now, state(), rover())
                if frame is not None:
                    if self.delivery is None:
                        self._publish(frame)
                    else:
                        self.delivery.push(frame)
                next_capture += self.period_s
                if next_capture < now - self.period_s:
                    next_capture = now  # fell behind (a loaded machine): skip, do not burst
            wake = next_capture
            if self.delivery is not None:
                delivered = self.delivery.take(time.monotonic())
                if delivered is not None:
                    self._publish(delivered)
                due = self.delivery.next_delivery_s
                if due is not None:
                    wake = min(wake, due)
            await asyncio.sleep(max(0.0, wake - time.monotonic()))
