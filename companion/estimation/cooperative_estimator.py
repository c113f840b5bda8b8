"""The cooperative estimator: vision plus the rover's broadcast velocity, in the rover's own frame.

``estimator = "cooperative"`` (paper §VI) fuses what the rover says about
itself with what the camera sees. The rover's navigation frame is its own:
its axes are turned against the UAV's by an angle δ nobody measured (SPEC
§5.6: at least 5°), so its velocity, acceleration and heading are δ off in
the UAV's frame — at 20 m/s, 20 · sin 5° = 1.7 m/s across the road.

The filter is the paper's (``TargetKalman``: the pad relative to the UAV,
[x, v_x, y, v_y]) with δ as a fifth state. Each new broadcast velocity v_b
is a measurement of the rover's ground velocity in the rover's frame,

    v_b = R(−δ) · (v_rel + v_uav),

fused as an extended Kalman filter (linearised at the estimate); the camera's
fixes keep fixing the position, and between them the correlation the
filter carries makes δ observable: the camera sees the direction the rover
moves in the UAV's frame, the broadcast tells it in the rover's. The
broadcast's acceleration, heading and yaw rate are turned by the estimated
δ before the filter and the controller use them.

Why here, and why it matters at speed: hovering 8 m behind a rover that
drives off at 20 m/s, the UAV sees the pad for a fraction of a second (the
camera looks at the ground below once it pitches to chase), then flies
15 s blind. Before this the relative velocity was vision's alone after the
first fixes: one fix taken while the UAV pitched at 200°/s moved it by
7.5 m/s (field profile, measured), and the UAV flew a kilometre past the
rover. With the broadcast fused, the along-track velocity is the rover's
own (0.1 m/s) and the across-track one as good as δ is known.

Through a blind stretch the estimate is ``rover_held`` (``valid`` keeps
meaning "the camera has it") as long as the rover is heard and the filter's
position spread is below ``blind_valid_sigma_m``: the rover is not lost,
only out of the camera's view, and the automaton's lost-target timer waits.
``fix_age_s`` stays the age of the last *camera* fix: a descent still needs
the pad in view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter

from companion.estimation.target_kalman import (
    KalmanTuning,
    StepMatrixCache,
    TargetKalman,
    control_matrix,
    transition_matrix,
)
from companion.estimation.vision_estimator import (
    TargetDetector,
    VisionEstimator,
    VisionEstimatorConfig,
    wrap_angle,
)
from companion.messages import CameraFrame, RoverState, TargetEstimate, VehicleTelemetry

_ROTATION = 4
_BIAS = [5, 6]
_DIM = 7


@dataclass(frozen=True)
class BroadcastTuning:
    """How far the rover's broadcast is trusted (defaults: SPEC §5.6's field figures, doubled)."""

    velocity_std_mps: float = 0.2
    rotation_std_deg: float = 10.0
    rotation_walk_dps: float = 0.01
    velocity_bias_std_mps: float = 0.1
    """Prior spread of β, the gap between the broadcast and what the camera sees (SPEC §5.6's
    autopilot velocity bias, 0.05 m/s, doubled)."""
    velocity_bias_tau_s: float = 30.0
    max_broadcast_age_s: float = 0.5
    blind_valid_sigma_m: float = 10.0


def rotate(vec_x: float, vec_y: float, angle_rad: float) -> tuple[float, float]:
    """(x, y) turned counter-clockwise by ``angle_rad``."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return c * vec_x - s * vec_y, s * vec_x + c * vec_y


class CooperativeKalman(TargetKalman):
    """X = [x, v_x, y, v_y, δ, β_x, β_y]: the paper's filter, the rover frame's rotation, and β.

    β is the UAV's own velocity error as the broadcast reveals it: the rover's
    ground velocity is v_rel + v_UAV, but the autopilot's v_UAV is off by a
    slowly wandering bias (SPEC §5.6: 0.05 m/s, τ = 30 s), so the broadcast
    measures v_rel + v̂_UAV + β. Without β the filter took the bias for
    relative motion: the controller saw the pad closing 0.1–0.15 m/s faster
    than it did, stopped short, and the last half metre, flown blind on that
    velocity, drifted 0.15 m more — Fig. 10a's second UAV touched down 0.31 m
    behind the centre (field profile). The camera's fixes pin v_rel, so β is
    observable whenever the pad is in view; blind, it holds its last value.
    """

    def __init__(
        self, tuning: KalmanTuning | None = None, broadcast: BroadcastTuning | None = None
    ) -> None:
        super().__init__(tuning)
        self.broadcast = broadcast or BroadcastTuning()
        self._kf = KalmanFilter(dim_x=_DIM, dim_z=2, dim_u=2)
        h = np.zeros((2, _DIM))
        h[0, 0] = h[1, 2] = 1.0
        self._kf.H = h
        self._kf.R = np.eye(2) * self.tuning.measurement_std_m**2
        self._q_unit = Q_continuous_white_noise(
            dim=2, dt=1.0, spectral_density=self._process_density(), block_size=2
        )
        self._step_matrices = StepMatrixCache(self._build_matrices)
        self._rotation_var = math.radians(self.broadcast.rotation_std_deg) ** 2
        self._rotation = 0.0
        self._bias = np.zeros(2)
        self._bias_cov = np.eye(2) * self.broadcast.velocity_bias_std_mps**2

    @property
    def rotation_rad(self) -> float:
        """δ: the rover frame's axes turned against the UAV's (0 until something is learnt)."""
        return float(self._kf.x[_ROTATION, 0]) if self.initialised else self._rotation

    @property
    def rotation_std_rad(self) -> float:
        return (
            math.sqrt(float(self._kf.P[_ROTATION, _ROTATION]))
            if self.initialised
            else (math.sqrt(self._rotation_var))
        )

    def initialise(
        self,
        measurement_xy: tuple[float, float],
        measurement_cov: np.ndarray | None = None,
        velocity_xy: tuple[float, float] = (0.0, 0.0),
        age_s: float = 0.0,
    ) -> None:
        """As the paper's filter; δ, β and their spreads carry over a re-initialisation.

        Both belong to the vehicles (the rover's frame, the autopilot's velocity),
        not to the track that was lost.
        """
        if self.initialised:
            self._rotation = float(self._kf.x[_ROTATION, 0])
            self._rotation_var = float(self._kf.P[_ROTATION, _ROTATION])
            self._bias = self._kf.x[_BIAS, 0].copy()
            self._bias_cov = self._kf.P[np.ix_(_BIAS, _BIAS)].copy()
        super().initialise(measurement_xy, measurement_cov, velocity_xy, age_s)
        self._kf.x[_ROTATION, 0] = self._rotation
        self._kf.x[_BIAS, 0] = self._bias
        self._kf.P[np.ix_(_BIAS, _BIAS)] = self._bias_cov

    @property
    def velocity_bias_xy(self) -> np.ndarray:
        """β: what the broadcast says the UAV's own velocity is off by (zero until learnt)."""
        if not self.initialised:
            return np.zeros(2)
        return self._kf.x[_BIAS, 0].copy()

    def _extend_prior(self, p: np.ndarray) -> None:
        p[_ROTATION, _ROTATION] = self._rotation_var
        p[np.ix_(_BIAS, _BIAS)] = self._bias_cov

    def _build_matrices(self, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        f = np.eye(_DIM)
        f[:4, :4] = transition_matrix(dt_s)
        b = np.zeros((_DIM, 2))
        b[:4, :] = control_matrix(dt_s)
        q = np.zeros((_DIM, _DIM))
        s = np.array([dt_s**1.5, dt_s**0.5, dt_s**1.5, dt_s**0.5])
        q[:4, :4] = self._q_unit * np.outer(s, s)
        q[_ROTATION, _ROTATION] = math.radians(self.broadcast.rotation_walk_dps) ** 2 * dt_s
        # β as a Gauss–Markov process: its stationary spread kept by this much walk per step.
        tuning = self.broadcast
        decay = math.exp(-dt_s / tuning.velocity_bias_tau_s)
        f[_BIAS, _BIAS] = decay
        q[_BIAS, _BIAS] = tuning.velocity_bias_std_mps**2 * (1.0 - decay * decay)
        return f, b, q

    def update_broadcast_velocity(
        self, velocity_rover_frame: tuple[float, float], uav_velocity_xy: tuple[float, float]
    ) -> bool:
        """Fuse one broadcast ground velocity (rover's frame) as an EKF measurement; True if used.

        Not gated: the rover's own velocity is authenticated (SecOC) and better
        than anything the camera differentiates; a filter that disagrees with it
        is the one that is wrong (a fix taken while the UAV pitched hard).
        """
        if not self.initialised:
            return False
        x = self._kf.x[:, 0]
        delta = float(x[_ROTATION])
        c, s = math.cos(delta), math.sin(delta)
        w0 = float(x[1]) + uav_velocity_xy[0] + float(x[_BIAS[0]])
        w1 = float(x[3]) + uav_velocity_xy[1] + float(x[_BIAS[1]])
        predicted = np.array([c * w0 + s * w1, -s * w0 + c * w1])
        h = np.zeros((2, _DIM))
        h[0, 1], h[0, 3], h[0, _ROTATION] = c, s, -s * w0 + c * w1
        h[1, 1], h[1, 3], h[1, _ROTATION] = -s, c, -c * w0 - s * w1
        h[0, _BIAS[0]], h[0, _BIAS[1]] = c, s
        h[1, _BIAS[0]], h[1, _BIAS[1]] = -s, c
        r = np.eye(2) * self.broadcast.velocity_std_mps**2
        innovation = np.asarray(velocity_rover_frame, dtype=float) - predicted
        # filterpy's linear update with z chosen so that z − H·x is the EKF's innovation.
        # (With H given, filterpy takes z as a column only.)
        z = (innovation + h @ x).reshape(2, 1)
        self._kf.update(z, R=r, H=h)
        self._kf.x[_ROTATION, 0] = wrap_angle(float(self._kf.x[_ROTATION, 0]))
        return True

    @property
    def position_sigma_m(self) -> float:
        """The larger axis of the position spread (1 σ)."""
        xx, xy, yy = self.position_covariance_xy
        half_trace, det = 0.5 * (xx + yy), xx * yy - xy * xy
        return math.sqrt(half_trace + math.sqrt(max(0.0, half_trace * half_trace - det)))

    @property
    def covariance(self) -> np.ndarray:
        """P over [x, v_x, y, v_y], 4×4 as the paper filter's (a copy)."""
        return self._kf.P[:4, :4].copy()


@dataclass(frozen=True)
class CooperativeConfig:
    broadcast: BroadcastTuning = field(default_factory=BroadcastTuning)


class CooperativeEstimator(VisionEstimator):
    """The TargetEstimator of ``estimator = "cooperative"`` (``estimator_factory``)."""

    source = "cooperative"

    def __init__(
        self,
        config: VisionEstimatorConfig,
        detector: TargetDetector,
        cooperative: CooperativeConfig | None = None,
    ) -> None:
        self.cooperative = cooperative or CooperativeConfig()
        super().__init__(replace(config, use_rover_state=True), detector)
        self._last_broadcast_t_s: float | None = None
        self._heard: RoverState | None = None

    def _new_filter(self) -> TargetKalman:
        return CooperativeKalman(self.config.kalman, self.cooperative.broadcast)

    @property
    def rotation_rad(self) -> float:
        assert isinstance(self.kalman, CooperativeKalman)
        return self.kalman.rotation_rad

    def in_uav_frame(self, rover: RoverState) -> RoverState:
        """The broadcast with its vectors and heading turned into the UAV's axes by δ."""
        delta = self.rotation_rad
        vx, vy = rotate(rover.velocity_mps[0], rover.velocity_mps[1], delta)
        ax, ay = rotate(rover.acceleration_mps2[0], rover.acceleration_mps2[1], delta)
        return replace(
            rover,
            velocity_mps=(vx, vy, rover.velocity_mps[2]),
            acceleration_mps2=(ax, ay, rover.acceleration_mps2[2]),
            heading_rad=wrap_angle(rover.heading_rad + delta),
        )

    def update(
        self, telemetry: VehicleTelemetry, frame: CameraFrame | None, rover: RoverState | None
    ) -> TargetEstimate | None:
        fresh = rover is not None and telemetry.t_s - rover.t_s <= (
            self.cooperative.broadcast.max_broadcast_age_s
        )
        self._heard = rover if fresh else None
        turned = None if self._heard is None else self.in_uav_frame(self._heard)
        estimate = super().update(telemetry, frame, turned)
        if estimate is None or self._heard is None:
            return estimate
        if self._heard.t_s != self._last_broadcast_t_s:
            self._last_broadcast_t_s = self._heard.t_s
            assert isinstance(self.kalman, CooperativeKalman)
            velocity = self._heard.velocity_mps
            uav_v = self.history.at(self._filter_t_s).velocity_mps
            if self.kalman.update_broadcast_velocity(
                (velocity[0], velocity[1]), (uav_v[0], uav_v[1])
            ):
                # From the telemetry the cycle's estimate was made from (its height
                # smoothed: the history's latest), not the raw one: a raw baro height here
                # put its 0.1 m sample noise into every estimate a broadcast refreshed, and
                # low over the pad the ground-effect compensation turned a height read
                # 0.2 m low into a quarter less thrust (the field campaign: 0.8-0.9 m/s
                # touchdowns off the pad).
                used = self.history.at(telemetry.t_s)
                estimate = self._estimate(used, self.in_uav_frame(self._heard))
        return estimate

    def _estimate(self, telemetry: VehicleTelemetry, rover: RoverState | None) -> TargetEstimate:
        estimate = super()._estimate(telemetry, rover)
        kalman = self.kalman
        if estimate.valid or self._heard is None or not isinstance(kalman, CooperativeKalman):
            return estimate
        # Out of the camera's view but heard: held while the spread allows finding it again.
        held = kalman.position_sigma_m < self.cooperative.broadcast.blind_valid_sigma_m
        return replace(estimate, rover_held=held)
