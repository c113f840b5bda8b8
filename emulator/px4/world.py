"""What the emulated vehicle flies through and touches: the surface under it and the wind.

The autopilot asks these of the world it is put in (fast mode's rover and
pad, hil's, ``emulator vehicle``'s) through two plain callables, so the
same vehicle runs on any clock and in any orchestrator.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class SurfaceSample:
    """What lies under the vehicle: the surface's height and the velocity of that point.

    For a moving pad, ``velocity_mps`` is the velocity of the pad's point
    under the vehicle (rover velocity plus yaw rate × lever arm), so a
    vehicle resting on it is carried along correctly.
    """

    height_m: float
    velocity_mps: Vec3 = (0.0, 0.0, 0.0)


SurfaceFn = Callable[[float, float, float], SurfaceSample]
"""surface(x_m, y_m, t_s) on the vehicle's clock, world frame."""

WindFn = Callable[[float], np.ndarray]
"""wind(dt_s) → air velocity (3-vector) for the next physics step, like WindField.step."""

_FLAT = SurfaceSample(0.0)


def flat_ground(x_m: float, y_m: float, t_s: float) -> SurfaceSample:
    """The default surface: level ground at z = 0, standing still."""
    return _FLAT


@dataclass(frozen=True, slots=True)
class ContactRecord:
    """The vehicle came down onto the surface: the truth the orchestrator scores from."""

    t_s: float
    position_m: Vec3
    velocity_mps: Vec3
    surface_velocity_mps: Vec3
    armed: bool
    mode: str
