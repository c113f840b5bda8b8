"""Estimate of the acceleration the model does not explain (drag, wind, hover-thrust error).

The SDRE regulator of eq. 15 has no integral action: a UAV pacing a 10 m/s
rover against 2.5 m/s² of drag would sit metres behind the pad for ever,
and a wrong hover thrust leaves a height offset. Like PX4's own hover-thrust
estimator, we compare the acceleration the vehicle actually has (from its
velocity telemetry) with the one its attitude and commanded thrust should
give, low-pass the difference, and subtract it from the next command.
"""

from __future__ import annotations

import math

import numpy as np

GRAVITY_MPS2 = 9.80665


def body_z_world(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """World direction of the body z axis, R = Rz(ψ)·Ry(θ)·Rx(φ), FLU."""
    sr, cr = math.sin(roll_rad), math.cos(roll_rad)
    sp, cp = math.sin(pitch_rad), math.cos(pitch_rad)
    sy, cy = math.sin(yaw_rad), math.cos(yaw_rad)
    bx, by = cr * sp, -sr
    return np.array([cy * bx - sy * by, sy * bx + cy * by, cr * cp])


class DisturbanceObserver:
    """First-order low-pass of (measured − modelled) acceleration, world frame."""

    DEFAULT_MAX_MPS2 = 4.0

    def __init__(self, time_constant_s: float = 1.0, max_mps2: float = DEFAULT_MAX_MPS2) -> None:
        self.time_constant_s = time_constant_s
        self.max_mps2 = max_mps2
        self.estimate_mps2 = np.zeros(3)
        self._last_t_s: float | None = None
        self._last_velocity: np.ndarray | None = None

    def reset(self) -> None:
        self.estimate_mps2 = np.zeros(3)
        self._last_t_s = None
        self._last_velocity = None

    def update(
        self,
        t_s: float,
        velocity_mps: np.ndarray,
        attitude_rad: tuple[float, float, float],
        thrust: float,
        hover_thrust: float,
    ) -> np.ndarray:
        """Feed one telemetry sample and the thrust last commanded; returns the estimate."""
        if self._last_t_s is not None and self._last_velocity is not None:
            dt = t_s - self._last_t_s
            if dt > 1e-6:
                measured = (velocity_mps - self._last_velocity) / dt
                modelled = thrust / hover_thrust * GRAVITY_MPS2 * body_z_world(*attitude_rad)
                modelled[2] -= GRAVITY_MPS2
                alpha = min(1.0, dt / self.time_constant_s)
                self.estimate_mps2 += alpha * ((measured - modelled) - self.estimate_mps2)
                norm = math.hypot(*self.estimate_mps2.tolist())
                if norm > self.max_mps2:
                    self.estimate_mps2 *= self.max_mps2 / norm
        self._last_t_s = t_s
        self._last_velocity = np.array(velocity_mps, dtype=float)
        return self.estimate_mps2
