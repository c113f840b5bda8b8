"""The relative-position Kalman filter (eq. 35–41): converges, predicts through gaps, gates."""

import numpy as np
import pytest

from companion.estimation.target_kalman import (
    KalmanTuning,
    ManeuveringTargetKalman,
    TargetKalman,
    control_matrix,
    transition_matrix,
)

DT = 1.0 / 30.0
NOISE_M = 0.05
R = np.eye(2) * NOISE_M**2
# A target known to keep its velocity: little process noise (the estimator's default is larger,
# for rover manoeuvres; the velocity noise of a white-acceleration filter grows as q^(3/4)).
STEADY = KalmanTuning(accel_psd_m2ps3=0.02)


def run_constant_velocity(kf, rng, p0, v, steps, t0=0.0):
    """Feed noisy fixes of p0 + v·t at 30 Hz; returns the true position after the last step."""
    truth = None
    for k in range(steps):
        t = t0 + k * DT
        truth = p0 + v * t
        if k or kf.initialised:
            kf.predict(DT)
        kf.update(tuple(truth + rng.normal(0.0, NOISE_M, 2)), R)
    return truth, t0 + (steps - 1) * DT


def converged_filter(seed=1):
    rng = np.random.default_rng(seed)
    kf = TargetKalman(STEADY)
    p0, v = np.array([10.0, -3.0]), np.array([1.5, -0.8])
    truth, t = run_constant_velocity(kf, rng, p0, v, 300)
    return kf, rng, p0, v, truth, t


def test_matrices_are_the_corrected_eq_35():
    f = transition_matrix(0.1)
    np.testing.assert_array_equal(f[3], [0, 0, 0, 1])  # the paper prints [0, 1, 0, 1]
    np.testing.assert_array_equal(f[0], [1, 0.1, 0, 0])
    np.testing.assert_array_equal(f[2], [0, 0, 1, 0.1])
    np.testing.assert_allclose(control_matrix(0.1)[:, 0], [0.005, 0.1, 0, 0])


def test_converges_on_a_constant_velocity_target_from_noisy_fixes():
    sq_p, sq_v = [], []
    for seed in range(5):
        kf, rng, p0, v, _, t = converged_filter(seed)  # 10 s of fixes, 5 cm noise per axis
        for k in range(1, 31):  # one more second, recording the errors
            truth = p0 + v * (t + k * DT)
            kf.predict(DT)
            kf.update(tuple(truth + rng.normal(0.0, NOISE_M, 2)), R)
            sq_p.append(float(np.sum((kf.position_xy - truth) ** 2)))
            sq_v.append(float(np.sum((kf.velocity_xy - v) ** 2)))
    assert np.sqrt(np.mean(sq_p)) < 0.03  # raw fixes: 0.07 m
    assert np.sqrt(np.mean(sq_v)) < 0.1
    assert np.sqrt(np.max(sq_p)) < 0.08
    assert kf.age_s == 0.0


def test_first_fix_initialises_and_reset_forgets():
    kf = TargetKalman()
    assert not kf.initialised
    kf.predict(DT)  # nothing to predict yet: no error, still uninitialised
    assert not kf.initialised
    assert kf.update((2.0, 3.0), R)
    assert kf.initialised
    np.testing.assert_allclose(kf.state, [2.0, 0.0, 3.0, 0.0])
    np.testing.assert_allclose(kf.covariance[np.ix_([0, 2], [0, 2])], R)
    kf.reset()
    assert not kf.initialised
    kf.initialise((1.0, 1.0), R, velocity_xy=(-2.0, 0.5))
    np.testing.assert_allclose(kf.velocity_xy, [-2.0, 0.5])


def test_predicts_through_missed_fixes_with_bounded_drift_and_growing_uncertainty():
    kf, _, p0, v, _, t = converged_filter()
    var_before = kf.covariance[0, 0]
    gap = 30  # one second without a fix
    for _ in range(gap):
        kf.predict(DT)
    truth = p0 + v * (t + gap * DT)
    error = kf.position_xy - truth
    assert np.linalg.norm(error) < 0.25  # a velocity error of ~0.1 m/s, integrated for 1 s
    p = kf.covariance
    assert abs(error[0]) < 3 * np.sqrt(p[0, 0]) and abs(error[1]) < 3 * np.sqrt(p[2, 2])
    assert kf.age_s == pytest.approx(gap * DT)
    assert kf.covariance[0, 0] > 5 * var_before


def test_known_relative_acceleration_is_followed_through_the_control_input():
    rng = np.random.default_rng(3)
    a = np.array([-4.0, 2.0])  # e.g. the UAV braking: the target accelerates relative to it
    errors = {}
    for use_input in (True, False):
        kf = TargetKalman(STEADY)
        p0, v0 = np.array([8.0, 0.0]), np.array([2.0, 0.0])
        kf.initialise(tuple(p0), R, velocity_xy=tuple(v0))
        sq_v = []
        for k in range(1, 61):
            t = k * DT
            truth = p0 + v0 * t + 0.5 * a * t * t
            kf.predict(DT, tuple(a) if use_input else None)
            kf.update(tuple(truth + rng.normal(0.0, NOISE_M, 2)), R)
            if k > 30:
                sq_v.append(float(np.sum((kf.velocity_xy - (v0 + a * t)) ** 2)))
        errors[use_input] = float(np.sqrt(np.mean(sq_v)))
    assert errors[True] < 0.15
    assert errors[False] > 5 * errors[True]


def test_gate_rejects_an_outlier_and_keeps_the_estimate():
    kf, rng, p0, v, _, t = converged_filter()
    kf.predict(DT)
    before = kf.state
    truth = p0 + v * (t + DT)
    assert not kf.update(tuple(truth + np.array([1.5, -1.0])), R)
    np.testing.assert_array_equal(kf.state, before)
    assert kf.last_mahalanobis2 > kf.tuning.gate_chi2
    kf.predict(DT)
    truth = p0 + v * (t + 2 * DT)
    assert kf.update(tuple(truth + rng.normal(0.0, NOISE_M, 2)), R)
    assert np.linalg.norm(kf.position_xy - truth) < 0.05


def test_persistent_disagreement_reinitialises_on_the_new_fixes():
    kf, _, p0, v, _, t = converged_filter()
    jumped = p0 + v * t + np.array([5.0, 0.0])  # the filter's lock was wrong
    accepted = []
    for _ in range(KalmanTuning().max_consecutive_rejections):
        kf.predict(DT)
        accepted.append(kf.update(tuple(jumped), R))
    assert accepted == [False] * (len(accepted) - 1) + [True]
    np.testing.assert_allclose(kf.position_xy, jumped)


def test_tuning_refuses_impossible_values():
    with pytest.raises(ValueError):
        KalmanTuning(accel_psd_m2ps3=0.0)
    with pytest.raises(ValueError):
        KalmanTuning(max_consecutive_rejections=0)


def test_maneuvering_filter_learns_the_rover_acceleration_the_paper_model_lags():
    """A rover braking and turning at (0.8, −0.5) m/s²: vision-only fixes, UAV hovering."""
    accel = np.array([0.8, -0.5])
    p0, v0 = np.array([6.0, 2.0]), np.array([2.0, 0.0])
    results = {}
    for name, kf in (("paper", TargetKalman()), ("maneuvering", ManeuveringTargetKalman())):
        rng = np.random.default_rng(3)
        velocity_errors, learned = [], []
        for k in range(240):  # 8 s at 30 Hz
            t = k * DT
            truth = p0 + v0 * t + 0.5 * accel * t * t
            if kf.initialised:
                kf.predict(DT)
            kf.update(tuple(truth + rng.normal(0.0, NOISE_M, 2)), R)
            if t > 3.0:
                velocity_errors.append(np.linalg.norm(kf.velocity_xy - (v0 + accel * t)))
                learned.append(kf.rover_acceleration_xy)
        rms = float(np.sqrt(np.mean(np.square(velocity_errors))))
        results[name] = (np.mean(learned, axis=0), rms)
    learned, rms = results["maneuvering"]
    # Mean-reverting (τ = 1 s, tuned on the corners of the paper's staircase), so it
    # under-reads a *constant* acceleration (≈ 0.65 of it here): direction right,
    # size partly, and the velocity lags less.
    along = learned @ accel / (accel @ accel)
    assert 0.4 < along < 1.2
    across = learned[0] * accel[1] - learned[1] * accel[0]
    assert abs(across) / np.linalg.norm(accel) < 0.1
    assert results["paper"][0].tolist() == [0.0, 0.0]
    assert rms < 0.8 * results["paper"][1]


def test_maneuvering_filter_lets_a_learned_acceleration_fade_while_blind():
    tuning = KalmanTuning(rover_accel_tau_s=1.0)
    kf = ManeuveringTargetKalman(tuning)
    rng = np.random.default_rng(4)
    accel = np.array([1.0, 0.0])
    for k in range(150):
        t = k * DT
        if kf.initialised:
            kf.predict(DT)
        kf.update(tuple(0.5 * accel * t * t + rng.normal(0.0, NOISE_M, 2)), R)
    learned = np.linalg.norm(kf.rover_acceleration_xy)
    for _ in range(60):  # 2 s without a fix
        kf.predict(DT)
    assert np.linalg.norm(kf.rover_acceleration_xy) == pytest.approx(learned * np.exp(-2.0), 0.01)
