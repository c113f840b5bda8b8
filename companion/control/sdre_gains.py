"""Riccati gains of the 7-state landing error model (paper eq. 15–19, 23).

The model is four decoupled integrator chains (x, y, z double integrators
and the yaw single integrator) and Q, R are diagonal, so the CARE splits per
chain and has a closed form. The closed form runs on the hot path every
control step; the general CARE (scipy) is the reference it is tested and
benchmarked against.

Double integrator ë = u, weights q1 (position), q2 (velocity), r:
    k1 = √(q1/r),  k2 = √(q2/r + 2·k1)
Single integrator ė = u, weight q, r:
    k = √(q/r)
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

N_STATES = 7
N_INPUTS = 4

# X = [e_x, ė_x, e_y, ė_y, e_z, ė_z, e_ψ]; U = [u1, u2, u3, u4].
A_MATRIX = np.zeros((N_STATES, N_STATES))
A_MATRIX[0, 1] = A_MATRIX[2, 3] = A_MATRIX[4, 5] = 1.0

B_MATRIX = np.zeros((N_STATES, N_INPUTS))
B_MATRIX[1, 0] = B_MATRIX[3, 1] = B_MATRIX[5, 2] = B_MATRIX[6, 3] = 1.0


def double_integrator_gains(q_pos: float, q_vel: float, r: float) -> tuple[float, float]:
    """LQR gains (k1, k2) of ë = u with Q = diag(q_pos, q_vel), R = r."""
    k1 = math.sqrt(q_pos / r)
    return k1, math.sqrt(q_vel / r + 2.0 * k1)


def single_integrator_gain(q: float, r: float) -> float:
    """LQR gain of ė = u with Q = q, R = r."""
    return math.sqrt(q / r)


def closed_form_gains(q_diag: np.ndarray, r_diag: np.ndarray) -> np.ndarray:
    """The 4×7 gain matrix K (U = −K X) from the per-chain closed form."""
    gains = np.zeros((N_INPUTS, N_STATES))
    for chain in range(3):
        k1, k2 = double_integrator_gains(
            float(q_diag[2 * chain]), float(q_diag[2 * chain + 1]), float(r_diag[chain])
        )
        gains[chain, 2 * chain] = k1
        gains[chain, 2 * chain + 1] = k2
    gains[3, 6] = single_integrator_gain(float(q_diag[6]), float(r_diag[3]))
    return gains


def care_gains(q_diag: np.ndarray, r_diag: np.ndarray) -> np.ndarray:
    """K = R⁻¹BᵀP with P from scipy's general continuous algebraic Riccati solver (eq. 19)."""
    r_matrix = np.diag(r_diag)
    p_matrix = scipy.linalg.solve_continuous_are(A_MATRIX, B_MATRIX, np.diag(q_diag), r_matrix)
    return np.linalg.solve(r_matrix, B_MATRIX.T @ p_matrix)


def gain_vector(gains: np.ndarray) -> tuple[float, ...]:
    """The seven non-zero entries of K, in state order (k1x, k2x, k1y, k2y, k1z, k2z, kψ)."""
    return (
        float(gains[0, 0]),
        float(gains[0, 1]),
        float(gains[1, 2]),
        float(gains[1, 3]),
        float(gains[2, 4]),
        float(gains[2, 5]),
        float(gains[3, 6]),
    )
