"""The height reference the z chain regulates to: rate-limited toward the mode's target.

The glide cone says how high the UAV may be for its horizontal error; left
to itself the z chain would chase that target at whatever speed its gains
give — 2 m/s or more still at the pad. A rate limit that shrinks with height
(fast up high, ``touchdown_speed_mps`` at the pad) makes the descent soft and
keeps the target in view, and the reference's own rate is fed to the chain
as ė_z so it tracks the profile rather than lagging it. This is a reference
governor around the SDRE regulator; the regulator itself is unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DescentLimits:
    touchdown_speed_mps: float = 0.35
    speed_per_height_per_s: float = 0.35
    max_descent_mps: float = 2.0
    max_climb_mps: float = 1.5
    max_lead_m: float = 0.15
    """How far the reference may run ahead of the UAV downward. Without a bound, a UAV
    held up (floating in ground effect, a gust from below) let the reference sink on
    at the touchdown speed; the z error grew and, once free, the UAV met the pad at
    0.5 m/s and more (field profile, Fig. 9b and 10b). Bounded, it arrives at the
    touchdown speed the profile asks for."""


class VerticalReference:
    def __init__(self, limits: DescentLimits) -> None:
        self.limits = limits
        self.height_m: float | None = None
        self.rate_mps = 0.0
        self._last_t_s: float | None = None

    def reset(self) -> None:
        self.height_m = None
        self._last_t_s = None
        self.rate_mps = 0.0

    def update(self, t_s: float, target_m: float, current_m: float) -> tuple[float, float]:
        """(reference height above the pad, its rate) after moving toward ``target_m``."""
        if self.height_m is None or self._last_t_s is None:
            self.height_m, self._last_t_s, self.rate_mps = current_m, t_s, 0.0
            return self.height_m, 0.0
        dt = max(0.0, t_s - self._last_t_s)
        self._last_t_s = t_s
        lim = self.limits
        descent = min(
            lim.max_descent_mps,
            lim.touchdown_speed_mps + lim.speed_per_height_per_s * max(0.0, self.height_m),
        )
        step = max(-descent * dt, min(lim.max_climb_mps * dt, target_m - self.height_m))
        floor = current_m - lim.max_lead_m
        if self.height_m + step < floor:
            # Held where the UAV can follow: no lower than max_lead_m below it, and still
            # sinking at most the profile's rate (never a climb the UAV did not ask for).
            step = max(step, min(0.0, floor - self.height_m))
        self.height_m += step
        self.rate_mps = step / dt if dt > 0.0 else 0.0
        return self.height_m, self.rate_mps
