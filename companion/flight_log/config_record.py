"""What a log says about how one UAV's pipeline was built, so replay can build it again.

``PipelineConfig`` alone is not enough: the estimator is chosen beside it
(truth, vision, cooperative), and replay needs both to rebuild the same
``LandingPipeline``. The record is a frozen dataclass like every message, so
the generic codec logs it and Foxglove shows it on ``/config/uavN``.
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.pipeline import PipelineConfig


@dataclass(frozen=True)
class ConfigRecord:
    """One UAV's pipeline configuration and the estimator it ran with."""

    uav_id: int
    estimator: str
    pipeline: PipelineConfig
    engagement: int = 1
    """Which engagement of the companion this pipeline flew (each starts a fresh one); a
    segment's repeat of the config keeps the number, so replay restarts only on a new one."""
