"""Releases recorded frames at the pace they were captured (``realtime = true``).

A recording replayed as fast as it decodes would hand the controller frames
far closer together in wall time than their timestamps say, which is not
what the vehicle will see. The schedule is anchored at the first frame and
never re-anchored: a reader that falls behind gets the late frames at once,
each with its own capture time, so no frame is skipped and a replay stays
deterministic.
"""

from __future__ import annotations


class RecordedPace:
    """Wall-clock release times for frames with recorded capture times."""

    def __init__(self) -> None:
        self._anchor: tuple[float, float] | None = None  # (capture t_s, wall time) of frame 0

    def wait_s(self, t_s: float, now_s: float) -> float:
        """How long to hold the frame captured at ``t_s`` when it is ready at wall ``now_s``."""
        if self._anchor is None:
            self._anchor = (t_s, now_s)
            return 0.0
        t0, wall0 = self._anchor
        return max(0.0, wall0 + (t_s - t0) - now_s)
