"""Flight logs: every run recorded to MCAP (Foxglove opens it), replayed, plotted.

The log records exactly the typed messages of each control cycle
(``companion.messages``), like PX4's ulog records uORB topics, so replay is
"feed the recorded inputs to a fresh ``LandingPipeline`` and compare". An
edge, not the middle: it writes files, so the pipeline never imports it.
Plots live in ``log_plots`` (imported on demand: matplotlib is heavy).
"""

from companion.flight_log.config_record import ConfigRecord
from companion.flight_log.log_reader import FlightLog, LogMessage, LogReadError, open_log
from companion.flight_log.recorder import FlightRecorder
from companion.flight_log.recording_pipeline import RecordingPipeline
from companion.flight_log.replay import (
    ESTIMATORS,
    VISION_INPUTS,
    RecordedDetections,
    ReplayError,
    ReplayReport,
    default_pipeline,
    replay,
    replay_main,
    run_replay,
)

__all__ = [
    "ESTIMATORS",
    "VISION_INPUTS",
    "ConfigRecord",
    "FlightLog",
    "FlightRecorder",
    "LogMessage",
    "LogReadError",
    "RecordedDetections",
    "RecordingPipeline",
    "ReplayError",
    "ReplayReport",
    "default_pipeline",
    "open_log",
    "replay",
    "replay_main",
    "run_replay",
]
