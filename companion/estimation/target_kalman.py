"""The paper's Kalman filter (§V.B, eq. 35–41, SPEC §3 corrections) on the pad relative to the UAV.

State X = [x, v_x, y, v_y]: the pad minus the UAV in the world frame. The
paper's model is constant relative velocity (eq. 35 with F's last row
[0, 0, 0, 1]); we add the relative acceleration as a known control input
(B·u, u = rover acceleration − UAV acceleration, whichever is known),
because the UAV itself accelerates at up to g·tan 35° ≈ 7 m/s² while
landing: without u the filter would have to learn that from the camera and
would lag by seconds; the paper's Fig. 4 blames exactly that ("oscillations
of the UAV") for its oscillatory velocity.

- Process noise: continuous white acceleration of spectral density q
  (m²/s³) per axis, discretised by filterpy's ``Q_continuous_white_noise``
  — it stands for the rover acceleration vision cannot see (paper
  assumption 4) and for the error in u.
- Measurement: position only, H picks x and y (eq. 37); R is given per
  measurement (the vision estimator derives it from pixel noise through the
  homography's Jacobian) or a fixed default.
- Update: filterpy's standard K = P̂Hᵀ(HP̂Hᵀ + R)⁻¹; filterpy writes P in
  the Joseph form, equal to (I − KH)P̂ for this optimal K and kept
  symmetric positive definite under round-off.
- Gate: a measurement whose squared Mahalanobis distance yᵀS⁻¹y exceeds
  ``gate_chi2`` (χ² with 2 degrees of freedom; 13.8 = 99.9 %) is rejected
  as an outlier (a red object that is not the pad, a reflection). After
  ``max_consecutive_rejections`` rejections in a row the filter is the one
  that is wrong (it lost the target while predicting), so it re-initialises
  on the next measurement.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter

_MATRIX_CACHE_SIZE = 64
_M = TypeVar("_M")
_POSITION = [0, 2]
_VELOCITY = [1, 3]


class StepMatrixCache(Generic[_M]):
    """A filter's step matrices by step length, built once each.

    A handful of step lengths recur (the control period, capture offsets
    between 50 Hz cycles and 30 Hz frames): keeping their matrices beats
    rebuilding them 50 times a second. Bounded: cleared when full.
    """

    def __init__(self, build: Callable[[float], _M], size: int = _MATRIX_CACHE_SIZE) -> None:
        self._build = build
        self._size = size
        self._by_dt: dict[float, _M] = {}

    def __call__(self, dt_s: float) -> _M:
        cached = self._by_dt.get(dt_s)
        if cached is None:
            if len(self._by_dt) >= self._size:
                self._by_dt.clear()
            cached = self._by_dt[dt_s] = self._build(dt_s)
        return cached


@dataclass(frozen=True)
class KalmanTuning:
    """Noise levels and the gate (defaults tuned on the synthetic chase of the estimator tests).

    ``accel_psd_m2ps3`` is q of the white-acceleration model, the one real
    trade-off: the velocity noise grows as q^(3/4), the lag behind an
    unseen rover acceleration shrinks as q^(−1/4). Measured with 30 Hz
    fixes from 10 m and 1.5 px of noise (RMS relative-velocity error):
    straight line 0.07 / 0.11 / 0.21 m/s and a 5 m sine at 2 m/s (2 m/s²
    peak) 0.72 / 0.38 / 0.33 m/s for q = 0.02 / 0.1 / 0.5. 0.3 sits
    between; a cooperative estimator, which knows the rover's
    acceleration, should lower it.
    """

    accel_psd_m2ps3: float = 0.3
    measurement_std_m: float = 0.1
    initial_velocity_std_mps: float = 5.0
    gate_chi2: float = 13.8
    max_consecutive_rejections: int = 5
    rover_jerk_psd_m2ps5: float = 1.0
    rover_accel_tau_s: float = 1.0
    initial_rover_accel_std_mps2: float = 0.5

    def __post_init__(self) -> None:
        if self.accel_psd_m2ps3 <= 0.0 or self.measurement_std_m <= 0.0:
            raise ValueError("process and measurement noise must be positive")
        if self.initial_velocity_std_mps <= 0.0 or self.gate_chi2 <= 0.0:
            raise ValueError("initial velocity std and gate must be positive")
        if self.max_consecutive_rejections < 1:
            raise ValueError("max_consecutive_rejections must be at least 1")
        if self.rover_jerk_psd_m2ps5 <= 0.0 or self.rover_accel_tau_s <= 0.0:
            raise ValueError("rover jerk density and acceleration time constant must be positive")


def transition_matrix(dt_s: float) -> np.ndarray:
    """F of eq. 35 with the last row corrected to [0, 0, 0, 1]."""
    return np.array(
        [[1.0, dt_s, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, dt_s], [0.0, 0.0, 0.0, 1.0]]
    )


def control_matrix(dt_s: float) -> np.ndarray:
    """B for u = (a_x, a_y) held over the step: Δp = ½a·dt², Δv = a·dt."""
    half = 0.5 * dt_s * dt_s
    return np.array([[half, 0.0], [dt_s, 0.0], [0.0, half], [0.0, dt_s]])


class TargetKalman:
    """The relative-position filter; initialises itself on the first measurement."""

    _pos: list[int] = _POSITION
    _vel: list[int] = _VELOCITY

    _order = 2  # states per axis: position, velocity

    def __init__(self, tuning: KalmanTuning | None = None) -> None:
        self.tuning = tuning or KalmanTuning()
        dim_x = 2 * self._order
        self._kf = KalmanFilter(dim_x=dim_x, dim_z=2, dim_u=2)
        h = np.zeros((2, dim_x))
        h[0, self._pos[0]] = h[1, self._pos[1]] = 1.0
        self._kf.H = h
        self._kf.R = np.eye(2) * self.tuning.measurement_std_m**2
        self._q_unit = Q_continuous_white_noise(
            dim=self._order, dt=1.0, spectral_density=self._process_density(), block_size=2
        )
        self._matrices_dt_s = -1.0
        self._step_matrices = StepMatrixCache(self._build_matrices)
        self.initialised = False
        self.age_s = 0.0
        self.consecutive_rejections = 0
        self.last_mahalanobis2 = 0.0

    def _process_density(self) -> float:
        """White acceleration for the paper's model."""
        return self.tuning.accel_psd_m2ps3

    def reset(self) -> None:
        """Forget the target: the next measurement initialises the filter."""
        self.initialised = False
        self.age_s = 0.0
        self.consecutive_rejections = 0

    def initialise(
        self,
        measurement_xy: tuple[float, float],
        measurement_cov: np.ndarray | None = None,
        velocity_xy: tuple[float, float] = (0.0, 0.0),
        age_s: float = 0.0,
    ) -> None:
        """Start at a measurement with a velocity prior (e.g. "the rover stands still": −v_UAV)."""
        cov = self._kf.R if measurement_cov is None else np.asarray(measurement_cov, dtype=float)
        x = np.zeros((self._kf.dim_x, 1))
        x[self._pos, 0] = measurement_xy
        x[self._vel, 0] = velocity_xy
        self._kf.x = x
        p = np.eye(self._kf.dim_x)
        p[self._vel, self._vel] = self.tuning.initial_velocity_std_mps**2
        self._extend_prior(p)
        p[np.ix_(self._pos, self._pos)] = cov
        self._kf.P = p
        self.initialised = True
        self.age_s = age_s
        self.consecutive_rejections = 0

    def _extend_prior(self, p: np.ndarray) -> None:
        """Set the initial variances of states beyond position and velocity (none here)."""

    def _matrices(self, dt_s: float) -> None:
        """F, B, Q for this step; recomputed only when dt changes.

        It changes often (fixes at 30 Hz between 50 Hz cycles), so Q is
        scaled from filterpy's unit-step matrix instead of rebuilt:
        Q(dt) = S·Q(1)·S with S = diag(dt^1.5, dt^0.5, …) reproduces
        dt³/3, dt²/2, dt exactly at a fraction of the cost.
        """
        if dt_s == self._matrices_dt_s:
            return
        self._kf.F, self._kf.B, self._kf.Q = self._step_matrices(dt_s)
        self._matrices_dt_s = dt_s

    def _build_matrices(self, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = np.array([dt_s**1.5, dt_s**0.5, dt_s**1.5, dt_s**0.5])
        return transition_matrix(dt_s), control_matrix(dt_s), self._q_unit * np.outer(s, s)

    def predict(self, dt_s: float, rel_accel_xy: tuple[float, float] | None = None) -> None:
        """Propagate by ``dt_s`` (eq. 35–36) under a known relative acceleration, if any."""
        if not self.initialised or dt_s <= 0.0:
            return
        self._matrices(dt_s)
        u = None if rel_accel_xy is None else np.array([[rel_accel_xy[0]], [rel_accel_xy[1]]])
        self._kf.predict(u=u)
        self.age_s += dt_s

    def mahalanobis2(
        self, measurement_xy: tuple[float, float], measurement_cov: np.ndarray | None = None
    ) -> float:
        """yᵀS⁻¹y of a measurement against the prediction: what the gate compares with χ²."""
        (c00, c01), (c10, c11) = np.asarray(
            self._kf.R if measurement_cov is None else measurement_cov, dtype=float
        ).tolist()
        x, p = self._kf.x, self._kf.P
        i, j = self._pos
        y0 = measurement_xy[0] - float(x[i, 0])
        y1 = measurement_xy[1] - float(x[j, 0])
        # S = P_pos + R is 2×2: its inverse in closed form (a LAPACK call cost more than the rest).
        s00, s01 = float(p[i, i]) + c00, float(p[i, j]) + c01
        s10, s11 = float(p[j, i]) + c10, float(p[j, j]) + c11
        det = s00 * s11 - s01 * s10
        return (y0 * (s11 * y0 - s01 * y1) + y1 * (s00 * y1 - s10 * y0)) / det

    def update(
        self,
        measurement_xy: tuple[float, float],
        measurement_cov: np.ndarray | None = None,
        age_s: float = 0.0,
    ) -> bool:
        """Fuse one position fix (eq. 37–41) unless the gate rejects it; True when it was used.

        ``age_s`` is how old the fix already is when it is fused at the
        filter's current time (the estimator shifts late frames forward);
        ``self.age_s`` becomes that, so validity counts from the capture.
        Uninitialised, the fix initialises the filter (with zero velocity).
        """
        cov = None if measurement_cov is None else np.asarray(measurement_cov, dtype=float)
        if not self.initialised:
            self.initialise(measurement_xy, cov, age_s=age_s)
            return True
        d2 = self.mahalanobis2(measurement_xy, cov)
        self.last_mahalanobis2 = d2
        if d2 > self.tuning.gate_chi2:
            self.consecutive_rejections += 1
            if self.consecutive_rejections >= self.tuning.max_consecutive_rejections:
                # The filter lost the target while predicting; restart on this fix, keeping the
                # velocity estimate as the prior (its spread reset to the initial one).
                v = self.velocity_xy
                self.initialise(measurement_xy, cov, (float(v[0]), float(v[1])), age_s)
                return True
            return False
        self._kf.update(np.array([measurement_xy[0], measurement_xy[1]]), R=cov)
        self.consecutive_rejections = 0
        self.age_s = age_s
        return True

    @property
    def position_xy(self) -> np.ndarray:
        return self._kf.x[self._pos, 0]  # fancy indexing: already a copy

    @property
    def velocity_xy(self) -> np.ndarray:
        return self._kf.x[self._vel, 0]  # fancy indexing: already a copy

    @property
    def velocity_variances(self) -> tuple[float, float]:
        """P's diagonal at v_x and v_y (without building the 4×4 covariance)."""
        i, j = self._vel
        p = self._kf.P
        return float(p[i, i]), float(p[j, j])

    @property
    def position_covariance_xy(self) -> tuple[float, float, float]:
        """P's (xx, xy, yy) at the relative position: the estimate's shown uncertainty."""
        i, j = self._pos
        p = self._kf.P
        return float(p[i, i]), float(p[i, j]), float(p[j, j])

    @property
    def rover_acceleration_xy(self) -> np.ndarray:
        """The paper's model has none: the rover is assumed not to accelerate (assumption 4)."""
        return np.zeros(2)

    @property
    def state(self) -> np.ndarray:
        """X = [x, v_x, y, v_y] (a copy)."""
        return self._kf.x[:, 0].copy()

    @property
    def covariance(self) -> np.ndarray:
        """P, 4×4, in the order of X (a copy)."""
        return self._kf.P.copy()


_MANEUVER_POSITION = [0, 3]
_MANEUVER_VELOCITY = [1, 4]
_MANEUVER_ACCEL = [2, 5]


class ManeuveringTargetKalman(TargetKalman):
    """The filter with the rover's acceleration as two more states, for vision alone.

    X = [x, v_x, a_x, y, v_y, a_y]: the relative position and velocity as in
    the paper, plus the *rover's* acceleration a (the UAV's own is the known
    input u, as before), so ẍ_rel = a − a_UAV. The rover's acceleration is a
    white-jerk process (filterpy's ``Q_continuous_white_noise`` of dimension
    3, density ``rover_jerk_psd_m2ps5``) that decays toward zero with
    ``rover_accel_tau_s`` while unobserved — a Singer-like model: turns and
    speed changes end, and a blind prediction should not extrapolate one
    forever.

    Why: vision alone cannot be told the rover's acceleration, and without it
    a UAV lags a rover in a 1 m-radius corner (1 m/s²) by ~0.45 m at
    touchdown — the pad's half width — where the constant-velocity model
    with the true acceleration lands within 0.06 m (paper Fig. 6e scenario,
    measured). Position fixes at 30 Hz observe the acceleration well. With
    a known rover state (cooperative) the paper's four-state filter is used.
    """

    _pos = _MANEUVER_POSITION
    _vel = _MANEUVER_VELOCITY
    _order = 3  # position, velocity, the rover's acceleration

    def _process_density(self) -> float:
        """White jerk of the rover's acceleration."""
        return self.tuning.rover_jerk_psd_m2ps5

    def _extend_prior(self, p: np.ndarray) -> None:
        """The rover's acceleration starts at zero with its own spread."""
        p[_MANEUVER_ACCEL, _MANEUVER_ACCEL] = self.tuning.initial_rover_accel_std_mps2**2

    def _build_matrices(self, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """F, B, Q for this step (Q scaled from the unit-step matrix, as in the base class)."""
        decay = float(np.exp(-dt_s / self.tuning.rover_accel_tau_s))
        axis = np.array([[1.0, dt_s, 0.5 * dt_s * dt_s], [0.0, 1.0, dt_s], [0.0, 0.0, decay]])
        f = np.zeros((6, 6))
        f[:3, :3] = axis
        f[3:, 3:] = axis
        half = 0.5 * dt_s * dt_s
        b = np.zeros((6, 2))
        b[0, 0], b[1, 0], b[3, 1], b[4, 1] = half, dt_s, half, dt_s
        s = np.array([dt_s**2.5, dt_s**1.5, dt_s**0.5] * 2)
        return f, b, self._q_unit * np.outer(s, s)

    @property
    def rover_acceleration_xy(self) -> np.ndarray:
        return self._kf.x[_MANEUVER_ACCEL, 0]  # fancy indexing: already a copy

    @property
    def state(self) -> np.ndarray:
        """X = [x, v_x, a_x, y, v_y, a_y] (a copy)."""
        return self._kf.x[:, 0].copy()

    @property
    def covariance(self) -> np.ndarray:
        """P over [x, v_x, y, v_y], 4×4 as the base class's (a copy)."""
        keep = [0, 1, 3, 4]
        return self._kf.P[np.ix_(keep, keep)].copy()
