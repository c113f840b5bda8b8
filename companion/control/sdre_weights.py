"""State-dependent weights Q(X) (paper eq. 42, regularised) and R (eq. 43).

Eq. 42 as printed cannot be used directly:
  * it divides by |e_x|, ||e_x| − 1|, |e_y|, ||e_y| − 1|, e_z² and e_z, so it is
    infinite at e_x = 0, |e_x| = 1, e_y = 0, |e_y| = 1 and e_z = 0 — exactly
    where a landing ends;
  * its velocity weights 20·ė·e_z / (0.01|e|) change sign with ė and e_z, so
    Q ≥ 0 (stability condition 5 of §IV.A) fails;
  * taken literally its z chain is an order of magnitude stiffer than its x
    chain, so the UAV drops to the ground long before it reaches the pad
    (SPEC §3: 6–7 m short at every rover speed).

What we keep: every term of eq. 42 and its state dependence (more position
weight as the horizontal error shrinks and as the UAV gets low, velocity
weight growing with the closing speed and the height, the descent weight
growing as the UAV comes over the pad, heading weight growing near the pad).
What we change, each a documented deviation:
  1. every singular denominator |v| becomes the smooth √(v² + δ²) (δ > 0), so
     Q is finite and C¹ everywhere;
  2. the velocity weights use absolute values and a floor, so Q ≥ 0 always
     and Q > 0 on the diagonal (the CARE is then well posed);
  3. each chain has a scale (``scale_xy``, ``scale_z``, ``scale_yaw``): with
     R of eq. 43 unchanged, these set how fast each chain closes. They were
     chosen so the horizontal chains close faster than the vertical one, as
     the paper's text and Fig. 7 describe (measurements in README).
  4. every term is capped (``max_term``) so one term cannot drive a gain
     past what a 0.15 s attitude loop can follow;
  5. the horizontal weights grow as the UAV comes down, up to (1 +
     ``final_gain``)× at the pad over the last ``final_height_m``: eq. 42
     stiffens them only as e_z → 0, which its regularisation (and our shaped
     height reference) flattens below a metre, so the horizontal error was
     still closing at touchdown — 0.3 m behind the pad on the paper's turning
     paths. Measured on the repository's suite (seed 0, ideal): touchdown
     error p95 0.35 m without it, 0.30 / 0.28 / 0.27 m with 3 / 8 / 15, and
     at 15 and more the descents start aborting (5–41 aborts on Fig. 9b).
The descent itself is gated by the glide cone in ``landing_reference``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# R of eq. 43: input weights on u1 (x), u2 (y), u3 (z), u4 (yaw).
R_DIAG = np.array([75000.0, 75000.0, 800.0, 500.0])


@dataclass(frozen=True)
class SdreWeights:
    """The coefficients of Q(X): eq. 42's numbers plus our regularisation and scales."""

    scale_xy: float = 100.0
    scale_vel_xy: float = 100.0
    scale_z: float = 200.0
    scale_vel_z: float = 800.0
    scale_yaw: float = 50.0
    delta_pos_m: float = 0.25
    delta_unit_m: float = 0.5
    delta_z_m: float = 1.0
    delta_h_m: float = 0.5
    vel_floor: float = 1.0
    max_term: float = 400.0
    final_gain: float = 8.0
    final_height_m: float = 1.5

    @classmethod
    def paper_literal(cls) -> SdreWeights:
        """Eq. 42's numbers with only the regularisation needed to evaluate it."""
        return cls(
            scale_xy=1.0,
            scale_vel_xy=1.0,
            scale_z=1.0,
            scale_vel_z=1.0,
            scale_yaw=1.0,
            delta_pos_m=1e-3,
            delta_unit_m=1e-3,
            delta_z_m=1e-3,
            delta_h_m=1e-3,
            vel_floor=1e-6,
            max_term=math.inf,
        )


def _smooth_abs(value: float, delta: float) -> float:
    return math.sqrt(value * value + delta * delta)


def _horizontal_weights(e: float, e_dot: float, e_z: float, w: SdreWeights) -> tuple[float, float]:
    """Eq. 42's position and velocity weights of one horizontal chain (x or y)."""
    cap = w.max_term
    ez_reg = _smooth_abs(e_z, w.delta_z_m)
    e_reg = _smooth_abs(e, w.delta_pos_m)
    q_pos = (
        1.0
        + min(cap, 100.0 * e * e / (ez_reg * ez_reg))
        + min(cap, 50.0 / _smooth_abs(abs(e) - 1.0, w.delta_unit_m))
        + min(cap, 100.0 / e_reg)
    )
    q_vel = w.vel_floor + min(cap, 20.0 * abs(e_dot) * ez_reg / (0.01 * e_reg))
    return w.scale_xy * q_pos, w.scale_vel_xy * q_vel


def q_of_state(x: np.ndarray, w: SdreWeights, height_m: float | None = None) -> np.ndarray:
    """Diagonal of Q(X) for X = [e_x, ė_x, e_y, ė_y, e_z, ė_z, e_ψ]; every entry > 0.

    Eq. 42 reads e_z as the height error to the pad. When the z chain tracks
    a shaped height reference instead (``vertical_reference``), X's e_z is
    only the tracking error, so the caller passes the UAV's height above the
    pad as ``height_m`` and the weights use it in e_z's place.
    """
    e_x, e_x_dot, e_y, e_y_dot, e_z = (float(v) for v in x[:5])
    if height_m is not None:
        e_z = -height_m
    cap = w.max_term
    q_x, q_vx = _horizontal_weights(e_x, e_x_dot, e_z, w)
    q_y, q_vy = _horizontal_weights(e_y, e_y_dot, e_z, w)
    if w.final_gain > 0.0:
        final = 1.0 + w.final_gain * max(0.0, 1.0 - abs(e_z) / w.final_height_m)
        q_x, q_vx, q_y, q_vy = q_x * final, q_vx * final, q_y * final, q_vy * final
    horizontal = math.sqrt(0.01 * (e_x * e_x + e_y * e_y) + w.delta_h_m * w.delta_h_m)
    ez_reg = _smooth_abs(e_z, w.delta_z_m)
    q_z = w.scale_z * (1.0 + min(cap, 30.0 * abs(e_z) / horizontal))
    q_vz = w.scale_vel_z * (w.vel_floor + min(cap, 1.0 / ez_reg))
    q_yaw = w.scale_yaw * (w.vel_floor + min(cap, 10.0 / ez_reg))
    return np.array([q_x, q_vx, q_y, q_vy, q_z, q_vz, q_yaw])
