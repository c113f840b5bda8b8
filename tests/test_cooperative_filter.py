"""The cooperative filter's velocity-bias state β: the autopilot's velocity error, learnt.

The field profile's autopilot reports the UAV's velocity with a wandering bias
(SPEC §5.6: 0.05 m/s, τ = 30 s). The broadcast gives the rover's true ground
velocity, so v_rel = v_rover − v̂_UAV carries the bias; the camera's fixes show
the true relative motion. Before β the filter split the difference and the
controller saw the pad closing faster than it did (Fig. 10a's second UAV landed
0.31 m behind the centre, field profile).
"""

from __future__ import annotations

import numpy as np
import pytest

from companion.estimation.cooperative_estimator import BroadcastTuning, CooperativeKalman

DT = 1.0 / 30.0


class Chase:
    """A UAV closing on a 2 m/s rover at 0.5 m/s; its telemetry reads ``bias`` low."""

    def __init__(self, bias: tuple[float, float]) -> None:
        self.rng = np.random.default_rng(3)
        self.rover_v = np.array([2.0, 0.0])
        self.uav_true_v = np.array([1.5, 0.2])
        self.uav_reported_v = self.uav_true_v - np.array(bias)
        self.rel = np.array([12.0, -3.0])
        self.true_rel_v = self.rover_v - self.uav_true_v
        self.steps = 0

    def fly(self, kalman: CooperativeKalman, seconds: float, camera: bool) -> None:
        for _ in range(round(seconds / DT)):
            if not kalman.initialised:
                velocity = self.rover_v - self.uav_reported_v
                kalman.initialise(tuple(self.rel), np.eye(2) * 0.05**2, tuple(velocity))
            else:
                kalman.predict(DT, (0.0, 0.0))
                if camera:
                    fix = self.rel + self.rng.normal(0.0, 0.05, 2)
                    kalman.update(tuple(fix), np.eye(2) * 0.05**2)
            if self.steps % 3 == 0:  # the broadcast at 10 Hz, SPEC §5.6's 0.1 m/s noise
                noisy = self.rover_v + self.rng.normal(0.0, 0.1, 2)
                kalman.update_broadcast_velocity(tuple(noisy), tuple(self.uav_reported_v))
            self.rel = self.rel + self.true_rel_v * DT
            self.steps += 1


def test_the_filter_learns_the_autopilots_velocity_bias_from_the_camera():
    chase = Chase((0.1, -0.08))
    kalman = CooperativeKalman()
    chase.fly(kalman, 20.0, camera=True)
    # Along the rover's motion β is β; across it a bias looks like the rover frame turned
    # (δ), and the filter may split it: what must come out right is v_rel itself.
    assert kalman.velocity_bias_xy[0] == pytest.approx(0.1, abs=0.03)
    assert kalman.velocity_xy == pytest.approx(chase.true_rel_v, abs=0.06)


def _blind_drift_m(kalman: CooperativeKalman) -> float:
    chase = Chase((0.1, 0.0))
    chase.fly(kalman, 20.0, camera=True)
    chase.fly(kalman, 1.5, camera=False)  # the last half metre, the pad below the view
    return float(np.hypot(*(kalman.position_xy - chase.rel)))


def test_blind_after_learning_the_position_drifts_little():
    """Learnt in view, β keeps the blind prediction on the pad; without it it drifts away."""
    drift = _blind_drift_m(CooperativeKalman())
    rigid = _blind_drift_m(CooperativeKalman(broadcast=BroadcastTuning(velocity_bias_std_mps=1e-6)))
    assert drift < 0.06
    assert rigid > 0.1  # the bias, 0.1 m/s × 1.5 s, what the field's last half metre showed
