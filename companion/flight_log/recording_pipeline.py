"""A ``LandingPipeline`` that records every step: the one hook a driver needs to log a flight.

Why a wrapper: fast mode, the hil service and the on-vehicle app all drive
the same pipeline object; wrapping it records config and every cycle
without any of them knowing how a log is written, and without touching the
pipeline (which stays I/O-free). Everything else is passed through.
"""

from __future__ import annotations

from typing import Any

from companion.flight_log.recorder import FlightRecorder
from companion.pipeline import CycleInputs, CycleOutputs, LandingPipeline


class RecordingPipeline:
    def __init__(
        self, pipeline: LandingPipeline, recorder: FlightRecorder, engagement: int = 1
    ) -> None:
        self.pipeline = pipeline
        self.recorder = recorder
        config = pipeline.config
        recorder.record_config(
            config.uav_id, config, estimator=pipeline.estimator.source, engagement=engagement
        )

    def step(self, inputs: CycleInputs) -> CycleOutputs:
        outputs = self.pipeline.step(inputs)
        self.recorder.record_cycle(self.pipeline.config.uav_id, inputs, outputs)
        return outputs

    def __getattr__(self, name: str) -> Any:
        return getattr(self.pipeline, name)
