"""Builds the target estimator a pipeline runs, by the name the scenario or config gives.

One place decides what "truth", "vision" and "cooperative" mean, so fast
mode, the companion service and log replay build the same object from the
same configuration (``PipelineConfig.vision`` holds the camera and noise
figures, and is logged with it):

- ``truth``: the rover state handed in is the ground truth (emulator only).
- ``vision``: the camera alone (paper §V); the rover state is ignored.
- ``cooperative``: vision plus the rover's own broadcast state (paper §VI):
  its velocity is fused, its acceleration drives the filter, its heading and
  yaw rate feed the controller, all turned from the rover's frame into the
  UAV's by an angle the filter learns (``cooperative_estimator``). The caller
  hands in the state the rover link *heard*, or None when the link is silent;
  the estimator then degrades to vision alone.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from companion.estimation.camera_geometry import CameraIntrinsics, MountedCamera
from companion.estimation.cooperative_estimator import CooperativeEstimator
from companion.estimation.truth import TruthEstimator
from companion.estimation.vision_estimator import VisionEstimator, VisionEstimatorConfig
from companion.pipeline import PipelineConfig, TargetEstimator
from companion.sensing.red_target_detector import RedTargetDetector

ESTIMATOR_NAMES = ("truth", "vision", "cooperative")


@dataclass(frozen=True)
class Calibration:
    """A camera's calibrated model, as OpenCV's ``calibrateCamera`` gives it (square pixels)."""

    focal_px: float
    principal_px: tuple[float, float]
    k1: float = 0.0
    k2: float = 0.0


class UnknownEstimatorError(ValueError):
    """The configuration names an estimator this build does not have."""


def build_estimator(name: str, config: PipelineConfig) -> TargetEstimator:
    if name == "truth":
        return TruthEstimator()
    if name == "vision":
        return VisionEstimator(replace(config.vision, use_rover_state=False), RedTargetDetector())
    if name == "cooperative":
        return CooperativeEstimator(config.vision, RedTargetDetector())
    raise UnknownEstimatorError(
        f"unknown estimator {name!r} (expected one of: {', '.join(ESTIMATOR_NAMES)})"
    )


def vision_config(
    *,
    width_px: int,
    height_px: int,
    hfov_deg: float,
    tilt_deg: float,
    pad_height_m: float,
    pixel_noise_px: float,
    calibration: Calibration | None = None,
    capture_latency_s: float = 0.0,
    capture_jitter_s: float = 0.0,
) -> VisionEstimatorConfig:
    """The estimator's figures from a camera description (a scenario's ``[camera]``).

    ``calibration`` is the camera's measured model where one was made (focal
    length, principal point, radial distortion); without it the pinhole of
    the field of view.
    """
    intrinsics = CameraIntrinsics(width_px, height_px, hfov_deg)
    if calibration is not None:
        intrinsics = replace(
            intrinsics,
            focal_px=calibration.focal_px,
            principal_px=calibration.principal_px,
            k1=calibration.k1,
            k2=calibration.k2,
        )
    camera = MountedCamera(intrinsics, tilt_deg)
    # The estimator's pixel noise stands for detection *and* attitude/time-sync error:
    # never below 1 px even when the image itself is clean.
    return VisionEstimatorConfig(
        camera=camera,
        pad_height_m=pad_height_m,
        pixel_noise_px=max(1.0, pixel_noise_px),
        capture_latency_s=capture_latency_s,
        capture_jitter_s=capture_jitter_s,
    )
