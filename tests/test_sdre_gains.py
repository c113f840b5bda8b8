"""The closed-form per-chain gains are the CARE's gains; Q(X) ≥ 0 and R > 0 everywhere."""

import numpy as np
import pytest

from companion.control.sdre_gains import (
    A_MATRIX,
    B_MATRIX,
    care_gains,
    closed_form_gains,
    double_integrator_gains,
)
from companion.control.sdre_weights import R_DIAG, SdreWeights, q_of_state
from emulator.bench.sdre_bench import gain_rel_diff, random_error_states

WEIGHT_SETS = [SdreWeights(), SdreWeights.paper_literal()]
SINGULAR_POINTS = [
    [0, 0, 0, 0, 0, 0, 0],
    [1, 0.5, -1, 0.2, 0, 0, 0],
    [-1, -3, 1, 3, 0, -1, 0.1],
    [0, 2.0, 0, -2.0, 1e-9, 0, 0],
    [1e-12, 0, 1 + 1e-12, 0, -1e-12, 0, 0],
]


def _states() -> np.ndarray:
    return np.vstack([random_error_states(500, seed=3), np.array(SINGULAR_POINTS, float)])


@pytest.mark.parametrize("weights", WEIGHT_SETS, ids=["designed", "paper-literal"])
def test_closed_form_gains_equal_care_gains_over_random_and_singular_states(weights):
    worst = 0.0
    for x in _states():
        q = q_of_state(x, weights)
        worst = max(worst, gain_rel_diff(closed_form_gains(q, R_DIAG), care_gains(q, R_DIAG)))
    assert worst < 1e-9


@pytest.mark.parametrize("weights", WEIGHT_SETS, ids=["designed", "paper-literal"])
def test_q_is_finite_and_positive_definite_everywhere(weights):
    for x in _states():
        q = q_of_state(x, weights)
        assert np.all(np.isfinite(q)), x
        assert np.all(q > 0.0), (x, q)
    assert np.all(R_DIAG > 0.0)


def test_height_argument_replaces_e_z_in_the_weights():
    x = np.array([2.0, 0.5, 0.0, 0.0, 0.1, 0.0, 0.0])
    w = SdreWeights()
    assert np.allclose(q_of_state(x, w, height_m=5.0), q_of_state(x * [1, 1, 1, 1, -50, 1, 1], w))


def test_double_integrator_closed_form_solves_the_riccati_equation():
    q1, q2, r = 3.0, 0.7, 11.0
    k1, k2 = double_integrator_gains(q1, q2, r)
    # K = R⁻¹BᵀP gives p12 = r·k1, p22 = r·k2; the (1,2) block of the CARE gives p11 = k1·p22.
    p12, p22 = r * k1, r * k2
    p11 = k1 * p22
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    p = np.array([[p11, p12], [p12, p22]])
    residual = a.T @ p + p @ a - p @ b @ b.T @ p / r + np.diag([q1, q2])
    assert np.max(np.abs(residual)) < 1e-9


def test_model_matrices_are_four_decoupled_integrator_chains():
    assert A_MATRIX.shape == (7, 7) and B_MATRIX.shape == (7, 4)
    assert {tuple(i) for i in np.argwhere(A_MATRIX)} == {(0, 1), (2, 3), (4, 5)}
    assert {tuple(i) for i in np.argwhere(B_MATRIX)} == {(1, 0), (3, 1), (5, 2), (6, 3)}


def test_gain_grows_as_the_horizontal_error_shrinks():
    """Eq. 42's 100/|e_x| term: more precision near the pad (bounded by regularisation)."""
    w = SdreWeights()
    far = closed_form_gains(q_of_state(np.array([8.0, 0, 0, 0, -10, 0, 0]), w), R_DIAG)
    near = closed_form_gains(q_of_state(np.array([0.05, 0, 0, 0, -10, 0, 0]), w), R_DIAG)
    assert near[0, 0] > far[0, 0]
    assert np.isfinite(near).all()
