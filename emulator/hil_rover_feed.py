"""What hil's rover-state feed tells the rover daemon: the rover's own navigation, or an oracle.

The daemon broadcasts what the rover knows of itself, so the feed carries,
under the field profile, the rover's own noisy navigation in its own frame
(``RoverBroadcast``), which the daemon's policy and every companion then use
— the camera estimators must cope with it, as on a vehicle.

The ``truth`` estimator is a debugging aid: it should fly an oracle of the
*relative* state, as in fast mode. Its companion computes pad − telemetry,
and under the field profile the telemetry is PX4's estimate, so the feed
carries the rover's truth shifted by that UAV's estimate error (GNSS bias,
baro drift). hil has one broadcast for all UAVs, so this is exact for one
UAV; with several, each has its own error and the feed stays the truth.
The error is low-passed (τ ``ORACLE_TAU_S``): the estimate's white part is
redrawn every physics step, while the companion sees other samples of it,
so only the slow part (the bias, which wanders over minutes) is shifted.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from emulator.px4.autopilot import Px4Autopilot
from emulator.realism.rover_broadcast import RoverBroadcast
from rover_link.messages import RoverState

ORACLE_TAU_S = 2.0


class RoverFeed:
    """The rover state sent to the daemon each feed cycle (``__call__(truth)``)."""

    def __init__(
        self,
        broadcast: RoverBroadcast,
        estimator: str,
        autopilots: list[Px4Autopilot],
    ) -> None:
        self.broadcast = broadcast
        self.oracle_of = autopilots[0] if estimator == "truth" and len(autopilots) == 1 else None
        self.truth_only = estimator == "truth"
        self._error: np.ndarray | None = None  # (position, velocity) estimate − truth, low-passed
        self._last_t_s: float | None = None

    def _estimate_error(self, autopilot: Px4Autopilot) -> np.ndarray:
        seen = autopilot.reported()
        real = autopilot.airframe.telemetry(autopilot.t_s)
        error = np.array([*seen.position_m, *seen.velocity_mps]) - np.array(
            [*real.position_m, *real.velocity_mps]
        )
        t_s = autopilot.t_s
        if self._error is None or self._last_t_s is None:
            self._error = error
        else:
            alpha = 1.0 - math.exp(-max(0.0, t_s - self._last_t_s) / ORACLE_TAU_S)
            self._error = self._error + alpha * (error - self._error)
        self._last_t_s = t_s
        return self._error

    def __call__(self, truth: RoverState) -> RoverState:
        if not self.truth_only:
            return self.broadcast(truth)
        if self.oracle_of is None or self.oracle_of.estimate is None:
            return truth
        e = self._estimate_error(self.oracle_of)
        return dataclasses.replace(
            truth,
            position_m=tuple(float(p + d) for p, d in zip(truth.position_m, e[:3], strict=True)),
            velocity_mps=tuple(
                float(v + d) for v, d in zip(truth.velocity_mps, e[3:], strict=True)
            ),
        )
