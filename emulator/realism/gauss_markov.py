"""First-order Gauss–Markov processes: the slowly wandering biases of the field profile.

A bias b with standard deviation σ and correlation time τ obeys
db = −b/τ dt + σ√(2/τ) dW; sampled at any step Δt it is exactly
b ← b·e^(−Δt/τ) + σ√(1 − e^(−2Δt/τ))·n, n ~ N(0, 1), and starts from its
stationary distribution N(0, σ²). This is the model EKF2-style error budgets
use for GNSS and baro biases (and the one the wind gusts already use).
"""

from __future__ import annotations

import math

import numpy as np


class GaussMarkov:
    """``dims`` independent stationary Gauss–Markov processes advanced on a clock."""

    def __init__(self, sigma: float, tau_s: float, rng: np.random.Generator, dims: int = 1) -> None:
        self.sigma = sigma
        self.tau_s = tau_s
        self._rng = rng
        self.value = rng.standard_normal(dims) * sigma if sigma > 0.0 else np.zeros(dims)
        self._t_s: float | None = None
        self._step: tuple[float, float, float] = (0.0, 1.0, 0.0)  # (Δt, decay, kick)

    def at(self, t_s: float) -> np.ndarray:
        """The process at ``t_s`` (times never go back; an earlier time returns the last value)."""
        if self.sigma <= 0.0:
            return self.value
        if self._t_s is None:
            self._t_s = t_s
            return self.value
        dt = t_s - self._t_s
        if dt > 0.0:
            # Called at fixed steps some 350 times a simulated second in the field: the
            # decay and kick of the last step are reused when the step repeats.
            last_dt, decay, kick = self._step
            if dt != last_dt:
                decay = math.exp(-dt / self.tau_s)
                kick = self.sigma * math.sqrt(1.0 - decay * decay)
                self._step = (dt, decay, kick)
            noise = self._rng.standard_normal(len(self.value))
            noise *= kick
            value = self.value * decay  # a new array: a caller may hold the last one
            value += noise
            self.value = value
            self._t_s = t_s
        return self.value


def white(sigma: float, rng: np.random.Generator, dims: int = 1) -> np.ndarray:
    """One draw of zero-mean white noise (zeros, with no draw, when ``sigma`` is 0)."""
    if sigma <= 0.0:
        return np.zeros(dims)
    return rng.standard_normal(dims) * sigma
