"""Vision-only target estimator (paper §V): detection → ground fix → Kalman filter → estimate.

Per control cycle (50 Hz), with a camera frame when one has arrived (30 Hz):

1. The detector (anything with ``detect(frame) -> Detection``, injected)
   finds the pad's pixel.
2. The pixel becomes a ground fix with the homography of eq. 31–34, built
   with the attitude and height **at the frame's capture time**: the frame
   is older than the telemetry of this cycle, and at a roll rate of 60°/s a
   50 ms mismatch would move a fix 14 m away by ~0.7 m. A short telemetry
   history is interpolated for that.
3. The fix's covariance is the pixel noise mapped through the homography's
   Jacobian (metres per pixel: grows with height and along the line of
   sight) plus a small floor.
4. The filter (``TargetKalman``) is predicted to the capture time, updated,
   and predicted to this cycle's time, with the UAV's own acceleration —
   the difference of its telemetry velocities — as the control input. A
   frame captured before the filter's time (late delivery) is shifted
   forward instead: UAV displacement from the history, rover displacement
   from its estimated velocity.
5. Paper assumption 3 says the rover's heading and yaw rate are known; in
   vision-only mode they are derived from the estimated rover ground
   velocity (filter relative velocity + UAV velocity) by a small
   [heading, yaw rate] Kalman filter while the rover moves faster than
   ``heading_min_speed_mps``, and held otherwise (starting from the UAV's
   yaw at the first detection: the camera looks ahead, so the UAV faces
   the rover when it first sees it).

``use_rover_state`` (off by default, because the emulator passes the true
rover state to every estimator) lets a known rover state supply the rover
acceleration (control input and output), heading and yaw rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter

from companion.estimation.camera_geometry import Attitude, MountedCamera
from companion.estimation.clipped_disc import ClippedDiscRules, fit_known_circle
from companion.estimation.clipped_disc import accepts as clipped_disc_accepts
from companion.estimation.ground_homography import (
    ground_homography,
    ground_jacobian,
    map_points_to_ground,
    map_to_ground,
    outline_area_on_ground,
    outline_centre_on_ground,
)
from companion.estimation.height_bias import HeightBiasFilter, HeightBiasTuning, SmoothedHeight
from companion.estimation.target_kalman import (
    KalmanTuning,
    ManeuveringTargetKalman,
    StepMatrixCache,
    TargetKalman,
)
from companion.estimation.target_selection import (
    SizeGate,
    ground_area_m2,
    log_size_error,
    undistort_detection,
)
from companion.estimation.telemetry_history import TelemetryHistory, wrap_angle
from companion.messages import CameraFrame, Detection, RoverState, TargetEstimate, VehicleTelemetry


class TargetDetector(Protocol):
    """Finds the pad in a frame (``companion.sensing.red_target_detector`` or any other).

    A detector that also has ``detect_candidates(frame) -> list[Detection]``
    (every plausible blob) lets the estimator choose among them
    (``target_selection``); with ``detect`` only, its detection is the one
    candidate. A detection with ``area_px`` 0 has no size to check.
    """

    def detect(self, frame: CameraFrame) -> Detection: ...


@dataclass(frozen=True)
class VisionEstimatorConfig:
    """Camera, pad and noise figures of one airframe.

    ``pixel_noise_px`` is the 1-σ error of the detected centroid *including*
    what attitude and time-sync errors look like in the image (0.5° of
    attitude is ~3 px at fx = 320): 1 px suits the emulator's rendering and
    a well synchronised autopilot; raise it for a loosely timed real camera.

    ``capture_latency_s`` is the camera's nominal capture-to-delivery delay:
    a live camera source stamps a frame when it arrives (``companion.sensing``),
    so the exposure happened this long before its stamp. Measured once per
    camera (a Pi camera module: 50–70 ms), never per frame; ``capture_jitter_s``
    its frame-to-frame spread (1 σ), which turns the UAV's rotation during
    that uncertainty into pixel noise (f·|ω|·σ_t: 0.2° at 20°/s and 10 ms).
    ``height_smoothing_s`` filters the autopilot's height sample noise
    (``height_bias.SmoothedHeight``; 0 keeps the raw height).

    ``clipped_disc`` says when a disc cut by the frame's edge still gives a fix.
    ``size_gate`` (the pad disc's diameter) picks the pad among red blobs and
    ``height_bias`` measures the autopilot height's bias from the disc's
    apparent size (``target_selection``, ``height_bias``); None turns either off.
    """

    camera: MountedCamera = field(default_factory=MountedCamera)
    pad_height_m: float = 0.4
    pixel_noise_px: float = 1.0
    capture_latency_s: float = 0.0
    capture_jitter_s: float = 0.0
    height_smoothing_s: float = 0.5
    size_gate: SizeGate | None = field(default_factory=SizeGate)
    height_bias: HeightBiasTuning | None = field(default_factory=HeightBiasTuning)
    clipped_disc: ClippedDiscRules | None = field(default_factory=ClippedDiscRules)
    """Fixes from a disc the frame's edge cuts (``clipped_disc``; needs ``size_gate``'s
    diameter and a running filter); None refuses every cut blob, as the paper does."""
    measurement_floor_m: float = 0.02
    max_age_s: float = 1.5
    history_s: float = 1.0
    heading_min_speed_mps: float = 0.3
    heading_accel_psd: float = 0.05
    use_rover_state: bool = False
    maneuvering_filter: bool = True
    kalman: KalmanTuning = field(default_factory=KalmanTuning)


SPEED_SIGMAS = 3.0


class RoverHeadingTracker:
    """Heading and yaw rate of the rover from its estimated ground velocity (paper assumption 3).

    A [ψ, ω] Kalman filter (filterpy) with white yaw acceleration, updated
    once per accepted fix (between fixes the velocity carries no new
    information, and feeding it again would make the filter overconfident).
    Each velocity gives ψ = atan2(v_y, v_x) with σ_ψ = σ_v / |v|, so a
    noisy or slow velocity barely moves it; the innovation is wrapped by
    moving the measurement next to the prediction. Below the minimum speed
    — or below ``SPEED_SIGMAS`` velocity standard deviations, where the
    direction of a standing rover's velocity would be the direction of the
    noise — the heading is held and the yaw rate reported as zero.
    """

    def __init__(
        self,
        min_speed_mps: float,
        yaw_accel_psd: float,
        max_yaw_rate_radps: float = math.radians(90.0),
        coast_tau_s: float = 0.7,
    ) -> None:
        self.min_speed_mps = min_speed_mps
        self.max_yaw_rate_radps = max_yaw_rate_radps
        self.coast_tau_s = coast_tau_s
        self._kf = KalmanFilter(dim_x=2, dim_z=1)
        self._kf.H = np.array([[1.0, 0.0]])
        self._q_unit = Q_continuous_white_noise(2, 1.0, yaw_accel_psd)
        self._step_matrices = StepMatrixCache(self._build_step_matrices)
        self._t_s = 0.0
        self.initialised = False
        self.moving = False

    def initialise(self, heading_rad: float, t_s: float) -> None:
        self._kf.x = np.array([[heading_rad], [0.0]])
        self._kf.P = np.diag([math.radians(30.0) ** 2, 0.5**2])
        self._t_s = t_s
        self.initialised = True
        self.moving = False

    @property
    def yaw_rate_radps(self) -> float:
        """The filter's yaw rate, clamped to what a ground vehicle does."""
        if not self.moving:
            return 0.0
        limit = self.max_yaw_rate_radps
        return max(-limit, min(limit, float(self._kf.x[1, 0])))

    def yaw_rate_at(self, t_s: float) -> float:
        """The yaw rate coasting from the last update: it decays, because turns end.

        Holding it would spin a target lost in a corner round and round (seen
        on the staircase before this: 110°/s of phantom yaw after 2 s blind).
        """
        age = max(0.0, t_s - self._t_s)
        return self.yaw_rate_radps * math.exp(-age / self.coast_tau_s)

    def heading_at(self, t_s: float) -> float:
        """The heading extrapolated with the decaying yaw rate from the last update to ``t_s``."""
        age = max(0.0, t_s - self._t_s)
        turned = self.yaw_rate_radps * self.coast_tau_s * (1.0 - math.exp(-age / self.coast_tau_s))
        return wrap_angle(float(self._kf.x[0, 0]) + turned)

    def _build_step_matrices(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """F and Q(dt) = S·Q(1)·S, as in TargetKalman."""
        s = np.array([dt_s**1.5, dt_s**0.5])
        return np.array([[1.0, dt_s], [0.0, 1.0]]), self._q_unit * np.outer(s, s)

    def update(
        self, ground_velocity_xy: tuple[float, float], velocity_std_mps: float, t_s: float
    ) -> None:
        speed = math.hypot(ground_velocity_xy[0], ground_velocity_xy[1])
        if speed < max(self.min_speed_mps, SPEED_SIGMAS * velocity_std_mps):
            if self.moving:
                self._kf.x[0, 0] = self.heading_at(t_s)
                self._kf.x[1, 0] = 0.0
                self._t_s = t_s
            self.moving = False
            return
        dt_s = t_s - self._t_s if self.moving else 0.0
        self.moving = True
        self._t_s = t_s
        if dt_s > 0.0:
            f, q = self._step_matrices(dt_s)
            self._kf.predict(F=f, Q=q)
        predicted = float(self._kf.x[0, 0])
        measured = predicted + wrap_angle(
            math.atan2(ground_velocity_xy[1], ground_velocity_xy[0]) - predicted
        )
        sigma = max(velocity_std_mps / speed, 1e-3)
        self._kf.update(measured, R=sigma * sigma)
        self._kf.x[0, 0] = wrap_angle(float(self._kf.x[0, 0]))


@dataclass(frozen=True, slots=True)
class GroundFix:
    """One detection turned into a relative position at its capture time, with its covariance."""

    t_s: float
    xy_m: tuple[float, float]
    cov_m2: np.ndarray
    telemetry: VehicleTelemetry
    detection: Detection | None = None
    area_ratio: float = 1.0
    """The blob's ground area over the pad disc's (1 when unknown)."""
    outline_sized: bool = False
    """``area_ratio`` is the outline's exact ground area, not the Jacobian's first-order one."""


class VisionEstimator:
    """The TargetEstimator of ``estimator = "vision"`` (``companion.pipeline``)."""

    source = "vision"

    def __init__(self, config: VisionEstimatorConfig, detector: TargetDetector) -> None:
        self.config = config
        self.detector = detector
        self.kalman = self._new_filter()
        self.heading = RoverHeadingTracker(config.heading_min_speed_mps, config.heading_accel_psd)
        self.history = TelemetryHistory(config.history_s)
        self.last_detection: Detection | None = None
        self.last_fix: GroundFix | None = None
        self._filter_t_s = 0.0
        self._last_t_s: float | None = None
        self.height_bias = HeightBiasFilter(config.height_bias)
        self.smoothed_height = SmoothedHeight(config.height_smoothing_s)

    def _new_filter(self) -> TargetKalman:
        """The paper's filter when the rover's state is known, else one that learns its motion."""
        if self.config.maneuvering_filter and not self.config.use_rover_state:
            return ManeuveringTargetKalman(self.config.kalman)
        return TargetKalman(self.config.kalman)

    def reset(self) -> None:
        """Forget the target and the history; the next detection starts over."""
        self.kalman.reset()
        self.heading = RoverHeadingTracker(
            self.config.heading_min_speed_mps, self.config.heading_accel_psd
        )
        self.history = TelemetryHistory(self.config.history_s)
        self.last_detection = None
        self.last_fix = None
        self._filter_t_s = 0.0
        self._last_t_s = None
        self.height_bias = HeightBiasFilter(self.config.height_bias)
        self.smoothed_height = SmoothedHeight(self.config.height_smoothing_s)

    @property
    def covariance(self) -> np.ndarray:
        """The filter's P over [x, v_x, y, v_y] (a copy)."""
        return self.kalman.covariance

    def ground_fix(self, detection: Detection, capture_t_s: float) -> GroundFix | None:
        """The detection's relative position from the pose at capture, or None if it has none."""
        if not detection.found or detection.pixel_xy is None:
            return None
        if not self.history.covers(capture_t_s):
            return None  # older than the history: the attitude then is unknown
        if detection.clipped and (
            self.config.clipped_disc is None
            or self.config.size_gate is None
            or not self.kalman.initialised
        ):
            return None  # a cut blob never starts a track
        pose = self.history.at(capture_t_s)
        intrinsics = self.config.camera.intrinsics
        gate = self.config.size_gate
        # A cut disc's area says nothing of its size: no lens area scale for it.
        sized = gate is not None and detection.area_px > 0.0 and not detection.clipped
        vertices = None
        if detection.outline_px:
            vertices = np.asarray(detection.outline_px, dtype=float).reshape(-1, 2)
        (u, v), lens, outline = undistort_detection(intrinsics, detection.pixel_xy, vertices, sized)
        height = self._height_above_pad(pose.position_m[2])
        attitude = Attitude(pose.roll_rad, pose.pitch_rad, pose.yaw_rad)
        g = ground_homography(height, attitude, self.config.camera, (u, v))
        if g is None:
            return None
        jac = ground_jacobian(g, u, v)
        floor2 = self.config.measurement_floor_m**2
        pixel_var = self.config.pixel_noise_px**2 + self._timing_pixel_var(capture_t_s)
        cov = pixel_var * (jac @ jac.T) + floor2 * np.eye(2)
        if detection.clipped:
            return self._clipped_fix(detection, outline, g, cov, capture_t_s, pose, height)
        ratio, outline_sized = 1.0, False
        if gate is not None and sized:
            disc_px = gate.disc_area_px(detection.area_px)
            ratio = ground_area_m2(disc_px, jac, lens) / gate.pad_area_m2
            if outline is not None and self._beyond_first_order(detection.area_px):
                area = outline_area_on_ground(g, outline)
                if area is not None:
                    ratio, outline_sized = area / gate.pad_area_m2, True
        xy = None
        if outline is not None:
            xy = outline_centre_on_ground(g, outline)
        if xy is None:
            xy = map_to_ground(g, u, v)
        return GroundFix(capture_t_s, xy, cov, pose, detection, ratio, outline_sized)

    def _beyond_first_order(self, area_px: float) -> bool:
        """A blob too large for the Jacobian's area (``HeightBiasTuning.max_radius_px``): the
        last metre over the pad, where the baro's drift still moves and nothing else measured
        it (the field campaign: 0.2 m in 1.5 s, a height read 25 % low, and with it the pad's
        offset, since the homography scales with the height: touchdowns 0.5 m off)."""
        tuning = self.config.height_bias
        return tuning is not None and not tuning.first_order_holds(area_px)

    def _clipped_fix(
        self,
        detection: Detection,
        arc_px: np.ndarray | None,
        g: np.ndarray,
        cov: np.ndarray,
        capture_t_s: float,
        pose: VehicleTelemetry,
        height_m: float,
    ) -> GroundFix | None:
        """The disc's centre fitted to the arc of its edge still in the frame (``clipped_disc``)."""
        rules, gate = self.config.clipped_disc, self.config.size_gate
        assert rules is not None and gate is not None
        if height_m < rules.min_height_m or arc_px is None:
            return None
        ground = map_points_to_ground(g, arc_px)  # the arc, undistorted (pinhole pixels)
        if ground is None:
            return None
        radius = 0.5 * gate.pad_diameter_m
        fit = fit_known_circle(ground, radius)
        if fit is None or not clipped_disc_accepts(fit, radius, rules):
            return None
        cov = cov + rules.extra_std_m**2 * np.eye(2)
        scale = fit.free_radius_m / radius
        return GroundFix(capture_t_s, fit.centre_xy, cov, pose, detection, scale * scale)

    def _timing_pixel_var(self, t_s: float) -> float:
        """Pixel variance from not knowing a frame's capture time better than the jitter."""
        jitter = self.config.capture_jitter_s
        if jitter <= 0.0:
            return 0.0
        a, b = self.history.at(t_s - 0.02), self.history.at(t_s + 0.02)
        rate2 = (
            (b.roll_rad - a.roll_rad) ** 2
            + (b.pitch_rad - a.pitch_rad) ** 2
            + wrap_angle(b.yaw_rad - a.yaw_rad) ** 2
        ) / 0.04**2
        focal = self.config.camera.intrinsics.fx_px
        return focal * focal * rate2 * jitter * jitter

    def _height_above_pad(self, reported_z_m: float) -> float:
        """The autopilot's height above the pad, less the bias the pad's size has shown."""
        return reported_z_m - self.config.pad_height_m - self.height_bias.bias_m

    def select_fix(self, detections: list[Detection], capture_t_s: float) -> GroundFix | None:
        """The pad among the blobs of one frame (``target_selection``), as a ground fix."""
        gate = self.config.size_gate
        fixes = [f for d in detections if (f := self.ground_fix(d, capture_t_s)) is not None]
        if gate is not None:
            fixes = [f for f in fixes if gate.accepts(f.area_ratio)]
        whole = [f for f in fixes if f.detection is None or not f.detection.clipped]
        if whole:
            fixes = whole  # a cut disc only when no whole one is in view
        if not fixes:
            return None
        if len(fixes) == 1:
            return fixes[0]
        if self.kalman.initialised:
            return min(fixes, key=lambda f: self.kalman.mahalanobis2(f.xy_m, f.cov_m2))
        return min(fixes, key=lambda f: log_size_error(f.area_ratio))

    def _detect(self, frame: CameraFrame, capture_t_s: float) -> GroundFix | None:
        """Detection, choice among blobs and the ground fix of one frame; sets last_detection."""
        candidates = getattr(self.detector, "detect_candidates", None)
        if candidates is None:
            self.last_detection = self.detector.detect(frame)
            detections = [self.last_detection] if self.last_detection.found else []
        else:
            detections = candidates(frame)
        fix = self.select_fix(detections, capture_t_s)
        if candidates is not None:
            chosen = fix.detection if fix is not None else None
            self.last_detection = chosen or Detection(frame.t_s, False)
        return fix

    def _rel_accel(self, t0_s: float, t1_s: float, rover: RoverState | None) -> tuple[float, float]:
        """u of the filter over [t0, t1]: rover acceleration (if known) − UAV acceleration."""
        ax, ay = self.history.mean_acceleration(t0_s, t1_s)
        if rover is not None:
            return rover.acceleration_mps2[0] - ax, rover.acceleration_mps2[1] - ay
        return -ax, -ay  # the rover's part, if modelled, is the filter's own state

    def _predict_to(self, t_s: float, rover: RoverState | None) -> None:
        if t_s > self._filter_t_s:
            self.kalman.predict(
                t_s - self._filter_t_s, self._rel_accel(self._filter_t_s, t_s, rover)
            )
            self._filter_t_s = t_s

    def _fuse(self, fix: GroundFix, rover: RoverState | None) -> bool:
        """Fuse one fix into the filter (initialising it if need be); True when it was used."""
        kalman = self.kalman
        if not kalman.initialised:
            uav_v = fix.telemetry.velocity_mps
            rover_v = (0.0, 0.0) if rover is None else rover.velocity_mps[:2]
            kalman.initialise(fix.xy_m, fix.cov_m2, (rover_v[0] - uav_v[0], rover_v[1] - uav_v[1]))
            self._filter_t_s = fix.t_s
            if not self.heading.initialised:
                self.heading.initialise(fix.telemetry.yaw_rad, fix.t_s)
            return True
        if fix.t_s >= self._filter_t_s:
            self._predict_to(fix.t_s, rover)
            accepted = kalman.update(fix.xy_m, fix.cov_m2)
        else:
            # Delivered after the filter moved on: carry the fix to the filter's time.
            lag = self._filter_t_s - fix.t_s
            uav_v1 = self.history.at(self._filter_t_s).velocity_mps
            moved = self.history.displacement(fix.t_s, self._filter_t_s)
            rel_v = kalman.velocity_xy
            shifted = (
                fix.xy_m[0] + (rel_v[0] + uav_v1[0]) * lag - moved[0],
                fix.xy_m[1] + (rel_v[1] + uav_v1[1]) * lag - moved[1],
            )
            accepted = kalman.update(shifted, fix.cov_m2, age_s=lag)
        if accepted and rover is None:
            self._track_heading()
        return accepted

    def _measure_height_bias(self, fix: GroundFix) -> None:
        """The pad's apparent size against the height the autopilot reported at its capture."""
        if self.config.height_bias is None or fix.detection is None:
            return
        reported = fix.telemetry.position_m[2] - self.config.pad_height_m
        rules = self.config.clipped_disc
        if fix.detection.clipped and rules is not None:
            # A cut disc's area is not the disc's, but its arc's radius is the disc's.
            scale = math.sqrt(fix.area_ratio)
            self.height_bias.update_from_scale(fix.t_s, reported, scale, rules.radius_relative_std)
            return
        self.height_bias.update(
            fix.t_s, reported, fix.area_ratio, fix.detection.area_px, fix.outline_sized
        )

    def _track_heading(self) -> None:
        """Feed the rover's ground velocity (relative + UAV's, at filter time) to the tracker."""
        rel_v = self.kalman.velocity_xy
        uav_v = self.history.at(self._filter_t_s).velocity_mps
        var_x, var_y = self.kalman.velocity_variances
        velocity_std = math.sqrt(0.5 * (var_x + var_y))
        ground_v = (float(rel_v[0]) + uav_v[0], float(rel_v[1]) + uav_v[1])
        self.heading.update(ground_v, velocity_std, self._filter_t_s)

    def update(
        self, telemetry: VehicleTelemetry, frame: CameraFrame | None, rover: RoverState | None
    ) -> TargetEstimate | None:
        known_rover = rover if self.config.use_rover_state else None
        if self._last_t_s is not None and telemetry.t_s < self._last_t_s:
            self.reset()  # the clock went back (a replay restarted): nothing before is valid
        if self.config.height_smoothing_s > 0.0:
            x, y, z = telemetry.position_m
            z = self.smoothed_height.update(telemetry.t_s, z, telemetry.velocity_mps[2])
            telemetry = replace(telemetry, position_m=(x, y, z))
        self.history.append(telemetry)
        if frame is not None:
            fix = self._detect(frame, frame.t_s - self.config.capture_latency_s)
            if fix is not None:
                self.last_fix = fix
                if self._fuse(fix, known_rover) and fix.detection is not None:
                    self._measure_height_bias(fix)
        else:
            self.last_detection = None
        self._last_t_s = telemetry.t_s
        if not self.kalman.initialised:
            return None
        self._predict_to(telemetry.t_s, known_rover)
        return self._estimate(telemetry, known_rover)

    def _estimate(self, telemetry: VehicleTelemetry, rover: RoverState | None) -> TargetEstimate:
        rel_p, rel_v = self.kalman.position_xy, self.kalman.velocity_xy
        uav_p, uav_v = telemetry.position_m, telemetry.velocity_mps
        if rover is not None:
            accel = rover.acceleration_mps2
            heading, yaw_rate = rover.heading_rad, rover.yaw_rate_radps
        else:
            rover_a = self.kalman.rover_acceleration_xy
            accel = (float(rover_a[0]), float(rover_a[1]), 0.0)
            heading = self.heading.heading_at(telemetry.t_s)
            yaw_rate = self.heading.yaw_rate_at(telemetry.t_s)
        return TargetEstimate(
            t_s=telemetry.t_s,
            source=self.source,
            rel_position_m=(
                float(rel_p[0]),
                float(rel_p[1]),
                -self._height_above_pad(uav_p[2]),
            ),
            rel_velocity_mps=(float(rel_v[0]), float(rel_v[1]), -uav_v[2]),
            rover_acceleration_mps2=accel,
            rover_heading_rad=heading,
            rover_yaw_rate_radps=yaw_rate,
            valid=self.kalman.age_s < self.config.max_age_s,
            fix_age_s=self.kalman.age_s,
            position_cov_m2=self.kalman.position_covariance_xy,
        )
