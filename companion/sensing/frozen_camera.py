"""A camera that freezes re-delivers its last buffer with fresh timestamps: catch it.

A stuck capture pipeline (a driver that stopped filling buffers, a
GStreamer element that re-pushes its last one) keeps the frame rate up and
the timestamps moving, so the watchdog's frame age never notices; the
estimator would take the old picture for a new fix and land on where the pad
*was*. A live sensor never gives two identical images in a row while the
vehicle moves (shot noise alone sees to that), so an exact repeat while the
vehicle has moved is dropped. Dropped frames read as no frame: the
estimator predicts, and the automaton's lost-target rules act
(``companion.safety.fault_table``: CAMERA_FROZEN). A still vehicle may see
a still scene, so repeats are then let through.

The fingerprint is a sparse sample of the pixels (every 8th row and
column), enough to tell a re-delivered buffer from a new exposure at a few
microseconds a frame.
"""

from __future__ import annotations

import math
import zlib

from companion.messages import CameraFrame, VehicleTelemetry

FROZEN_AFTER_REPEATS = 3
MOVED_M = 0.02
TURNED_RAD = math.radians(0.2)


def fingerprint(frame: CameraFrame) -> int:
    return zlib.crc32(frame.image_bgr[::8, ::8].tobytes())


class FrozenCameraFilter:
    def __init__(self) -> None:
        self._last: tuple[int, VehicleTelemetry] | None = None
        self.repeats = 0
        self.dropped = 0

    @property
    def frozen(self) -> bool:
        """Several repeats in a row: the camera is frozen (for the log and health)."""
        return self.repeats >= FROZEN_AFTER_REPEATS

    def admit(self, frame: CameraFrame | None, telemetry: VehicleTelemetry) -> CameraFrame | None:
        """The frame, or None when it repeats the previous image while the vehicle moved."""
        if frame is None:
            return None
        print_ = fingerprint(frame)
        last = self._last
        if last is not None and last[0] == print_ and _moved(last[1], telemetry):
            self.repeats += 1
            self.dropped += 1
            return None
        self._last = (print_, telemetry)
        self.repeats = 0
        return frame


def _moved(before: VehicleTelemetry, now: VehicleTelemetry) -> bool:
    if math.dist(before.position_m, now.position_m) > MOVED_M:
        return True
    turned = max(
        abs(now.roll_rad - before.roll_rad),
        abs(now.pitch_rad - before.pitch_rad),
        abs(math.remainder(now.yaw_rad - before.yaw_rad, math.tau)),
    )
    return turned > TURNED_RAD
