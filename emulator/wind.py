"""Wind and gusts from the scenario's [disturbance] table.

Mean wind plus a gust per horizontal axis as an Ornstein–Uhlenbeck process
(std ``gust_std_mps``, correlation time ``gust_tau_s``): coloured like real
turbulence, stationary, and drawn from the run's own seeded generator so the
run stays a pure function of the seed.
"""

from __future__ import annotations

import math

import numpy as np

from emulator.scenario import DisturbanceSpec


class WindField:
    def __init__(self, spec: DisturbanceSpec, rng: np.random.Generator) -> None:
        self.spec = spec
        self.rng = rng
        self.mean_mps = np.array([spec.wind_mps[0], spec.wind_mps[1], 0.0])
        self.gust_mps = np.zeros(3)

    def step(self, dt_s: float) -> np.ndarray:
        """The air velocity for the next ``dt_s``."""
        std = self.spec.gust_std_mps
        if std > 0.0:
            decay = math.exp(-dt_s / self.spec.gust_tau_s)
            noise = self.rng.standard_normal(2) * std * math.sqrt(1.0 - decay * decay)
            self.gust_mps[:2] = self.gust_mps[:2] * decay + noise
        return self.mean_mps + self.gust_mps
