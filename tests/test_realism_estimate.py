"""The autopilot's estimate and the rover's broadcast hold to their SPEC §5.6 magnitudes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.messages import RoverState, VehicleTelemetry
from emulator.realism import FIELD, IDEAL
from emulator.realism.autopilot_estimate import AutopilotEstimate
from emulator.realism.rover_broadcast import RoverBroadcast

HOURS = 1.5
VEHICLES = 4


def _truth(t_s: float) -> VehicleTelemetry:
    return VehicleTelemetry(t_s, (3.0, -2.0, 10.0), (1.0, 0.5, 0.0), 0.01, -0.02, 0.3)


def _errors(spec=FIELD):
    """Estimate − truth at 1 Hz for 1.5 hours on four vehicles, plus a twin 1 ms later."""
    rows, twins = [], []
    for index in range(VEHICLES):
        model = AutopilotEstimate(spec, seed=11, index=index)
        per, twin = [], []
        for k in range(int(HOURS * 3600)):
            for t, out in ((k, per), (k + 1e-3, twin)):
                truth = _truth(float(t))
                est = model(truth)
                out.append(
                    [
                        *(np.subtract(est.position_m, truth.position_m)),
                        *(np.subtract(est.velocity_mps, truth.velocity_mps)),
                        est.roll_rad - truth.roll_rad,
                        est.pitch_rad - truth.pitch_rad,
                        est.yaw_rad - truth.yaw_rad,
                    ]
                )
        rows.append(per)
        twins.append(twin)
    return np.array(rows), np.array(twins)


@pytest.fixture(scope="module")
def errors():
    return _errors()


def _lag_correlation(series: np.ndarray, lag: int) -> float:
    x = series - series.mean()
    return float((x[:-lag] * x[lag:]).mean() / x.var())


def test_position_error_is_gnss_white_noise_on_a_wandering_bias(errors):
    rows, twins = errors
    horizontal = rows[:, :, :2].reshape(-1)
    total = math.hypot(FIELD.position_bias_m, FIELD.position_white_m)
    assert horizontal.std() == pytest.approx(total, rel=0.2)
    # A millisecond apart the bias has not moved: the difference is the white noise alone.
    white = (twins[:, :, :2] - rows[:, :, :2]).reshape(-1) / math.sqrt(2.0)
    assert white.std() == pytest.approx(FIELD.position_white_m, rel=0.1)
    # The bias wanders with τ = 120 s: correlated over a minute, e⁻¹ after τ, gone after 5τ.
    x = rows[:, :, 0]
    lag_tau = np.mean([_lag_correlation(v, 120) for v in x])
    assert 0.2 < lag_tau < 0.55
    assert np.mean([_lag_correlation(v, 600) for v in x]) < 0.15


def test_height_drifts_like_a_baro(errors):
    rows, twins = errors
    z = rows[:, :, 2].reshape(-1)
    assert z.std() == pytest.approx(math.hypot(0.5, 0.1), rel=0.2)
    white = (twins[:, :, 2] - rows[:, :, 2]).reshape(-1) / math.sqrt(2.0)
    assert white.std() == pytest.approx(FIELD.height_white_m, rel=0.1)


def test_velocity_error_and_attitude_error_spreads(errors):
    rows, _ = errors
    velocity = rows[:, :, 3:6].reshape(-1)
    assert velocity.std() == pytest.approx(math.hypot(0.05, 0.05), rel=0.15)
    tilt = np.degrees(rows[:, :, 6:8].reshape(-1))
    assert tilt.std() == pytest.approx(FIELD.attitude_error_deg, rel=0.3)
    heading = np.degrees(rows[:, :, 8].reshape(-1))
    assert heading.std() == pytest.approx(FIELD.heading_error_deg, rel=0.3)
    # Slowly varying (τ = 60 s): a second apart it moved by σ·√(2/τ) ≈ 0.37°, not by 2°.
    steps = np.degrees(np.diff(rows[:, :, 8], axis=1)).reshape(-1)
    assert steps.std() == pytest.approx(2.0 * math.sqrt(2.0 / 60.0), rel=0.1)


def test_the_ideal_estimate_is_the_truth_and_the_field_one_is_deterministic():
    model = AutopilotEstimate(IDEAL, seed=3)
    assert model(_truth(1.0)) == _truth(1.0)
    a = [AutopilotEstimate(FIELD, seed=3, index=1)(_truth(t)) for t in (0.0, 1.0)]
    b = [AutopilotEstimate(FIELD, seed=3, index=1)(_truth(t)) for t in (0.0, 1.0)]
    assert a == b
    twin = AutopilotEstimate(FIELD, seed=3, index=1)
    assert twin(_truth(0.0)) == twin(_truth(0.0))  # asking twice draws nothing new


def _rover(t_s: float, heading: float = 0.4) -> RoverState:
    return RoverState(
        t_s,
        (5.0 * t_s * math.cos(heading), 5.0 * t_s * math.sin(heading), 0.4),
        (5.0 * math.cos(heading), 5.0 * math.sin(heading), 0.0),
        (0.0, 0.0, 0.0),
        heading,
        0.0,
    )


def test_the_rover_broadcasts_in_its_own_frame_with_gnss_noise():
    broadcast = RoverBroadcast(FIELD, seed=5)
    assert math.hypot(*broadcast.origin_m) == pytest.approx(20.0)
    assert abs(math.degrees(broadcast.rotation_rad)) == pytest.approx(5.0)
    samples = [(_rover(float(t)), broadcast(_rover(float(t)))) for t in range(0, 7200, 2)]
    heading_offsets = [
        math.remainder(truth.heading_rad - heard.heading_rad, math.tau) for truth, heard in samples
    ]
    assert np.mean(heading_offsets) == pytest.approx(broadcast.rotation_rad, abs=math.radians(0.1))
    assert np.degrees(np.std(heading_offsets)) == pytest.approx(1.0, rel=0.15)
    # Undo the frame: what is left is the GNSS error, white 0.5 m on a 1 m bias.
    c, s = math.cos(broadcast.rotation_rad), math.sin(broadcast.rotation_rad)
    errors = []
    velocity_errors = []
    for truth, heard in samples:
        x, y = heard.position_m[:2]
        wx = c * x - s * y + broadcast.origin_m[0]
        wy = s * x + c * y + broadcast.origin_m[1]
        errors.append((wx - truth.position_m[0], wy - truth.position_m[1]))
        vx, vy = heard.velocity_mps[:2]
        velocity_errors.append(
            (c * vx - s * vy - truth.velocity_mps[0], s * vx + c * vy - truth.velocity_mps[1])
        )
    errors = np.array(errors)
    assert errors.std() == pytest.approx(math.hypot(1.0, 0.5), rel=0.3)
    assert np.std(velocity_errors) == pytest.approx(0.1, rel=0.1)
    assert np.abs(np.mean(velocity_errors, axis=0)).max() < 0.01


def test_an_ideal_broadcast_is_the_truth():
    broadcast = RoverBroadcast(IDEAL, seed=5)
    assert broadcast(_rover(3.0)) == _rover(3.0)
