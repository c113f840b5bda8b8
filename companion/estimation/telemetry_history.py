"""The UAV's recent telemetry, at any instant in it: where the camera was when a frame was taken.

A frame is delivered 60 ms after its exposure (SPEC §5.6) and fused later
still; the ground fix needs the attitude and height of the capture instant, and
carrying the fix to the filter's time needs how far the UAV moved meanwhile.
"""

from __future__ import annotations

import itertools
import math
from collections import deque

from companion.messages import VehicleTelemetry


def wrap_angle(angle_rad: float) -> float:
    """Angle in [−π, π) (kept here so estimation does not depend on the control package)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


class TelemetryHistory:
    """The last ``history_s`` of telemetry, interpolated at a frame's capture time."""

    def __init__(self, history_s: float) -> None:
        self.history_s = history_s
        self._samples: deque[VehicleTelemetry] = deque()

    def append(self, telemetry: VehicleTelemetry) -> None:
        samples = self._samples
        while samples and telemetry.t_s <= samples[-1].t_s:
            samples.pop()  # a repeated (or earlier) stamp replaces what it contradicts
        samples.append(telemetry)
        while samples[-1].t_s - samples[0].t_s > self.history_s and len(samples) > 2:
            samples.popleft()

    def covers(self, t_s: float) -> bool:
        """True unless ``t_s`` is older than the oldest sample (newer is clamped to the latest)."""
        return bool(self._samples) and t_s >= self._samples[0].t_s - 1e-9

    def at(self, t_s: float) -> VehicleTelemetry:
        """Telemetry interpolated linearly at ``t_s`` (yaw across the wrap), clamped at the ends."""
        samples = self._samples
        if t_s >= samples[-1].t_s:
            return samples[-1]
        if t_s <= samples[0].t_s:
            return samples[0]
        i = len(samples) - 1
        while samples[i - 1].t_s > t_s:
            i -= 1
        a, b = samples[i - 1], samples[i]
        f = (t_s - a.t_s) / (b.t_s - a.t_s)

        def lerp3(p: tuple[float, ...], q: tuple[float, ...]) -> tuple[float, float, float]:
            return (
                p[0] + f * (q[0] - p[0]),
                p[1] + f * (q[1] - p[1]),
                p[2] + f * (q[2] - p[2]),
            )

        return VehicleTelemetry(
            t_s=t_s,
            position_m=lerp3(a.position_m, b.position_m),
            velocity_mps=lerp3(a.velocity_mps, b.velocity_mps),
            roll_rad=a.roll_rad + f * (b.roll_rad - a.roll_rad),
            pitch_rad=a.pitch_rad + f * (b.pitch_rad - a.pitch_rad),
            yaw_rad=wrap_angle(a.yaw_rad + f * wrap_angle(b.yaw_rad - a.yaw_rad)),
            armed=b.armed,
            landed=b.landed,
        )

    def displacement(self, t0_s: float, t1_s: float) -> tuple[float, float]:
        """Horizontal ∫v dt over [t0, t1] by the trapezoid rule on the samples between.

        The UAV's own motion over a frame's lag, from velocities rather than the
        difference of two positions: a GNSS position carries ~0.1 m of white
        noise per sample (SPEC §5.6), its velocity 0.05 m/s, which over a 60 ms
        lag moves the result by 3 mm instead of 14 cm.
        """
        if t1_s - t0_s <= 1e-9:
            return 0.0, 0.0
        times = [t0_s] + [s.t_s for s in self._samples if t0_s < s.t_s < t1_s] + [t1_s]
        dx = dy = 0.0
        previous = self.at(times[0]).velocity_mps
        for a, b in itertools.pairwise(times):
            current = self.at(b).velocity_mps
            dx += 0.5 * (previous[0] + current[0]) * (b - a)
            dy += 0.5 * (previous[1] + current[1]) * (b - a)
            previous = current
        return dx, dy

    def mean_acceleration(self, t0_s: float, t1_s: float) -> tuple[float, float]:
        """Horizontal (v(t1) − v(t0)) / (t1 − t0): the UAV acceleration averaged over a step.

        Held over the step in the filter's B·u, it reproduces the UAV's
        displacement by the trapezoid rule, exactly for piecewise-linear
        velocity.
        """
        if t1_s - t0_s <= 1e-9:
            return 0.0, 0.0
        v0, v1 = self.at(t0_s).velocity_mps, self.at(t1_s).velocity_mps
        dt = t1_s - t0_s
        return (v1[0] - v0[0]) / dt, (v1[1] - v0[1]) / dt
