"""Replay: the recorded inputs through a freshly built pipeline, setpoints compared with the log.

Why it can be exact: ``LandingPipeline`` is deterministic and I/O-free, the
log holds every cycle's inputs bit for bit (``message_codec``), and the
pipeline is rebuilt from the recorded ``PipelineConfig`` and estimator. So
a replay of an unchanged build reproduces every setpoint exactly, and any
difference means the code (or the config a ``pipeline_factory`` injects)
behaves differently — with the first cycle where it does.

Cycles are regrouped by their MCAP sequence number (one per UAV and
cycle). A cycle that logged no setpoint is one where the pipeline returned
none (on the pad); a cycle cut by a crash is not in the log at all, so a
killed log replays up to the last whole chunk.

Estimators: ``ESTIMATORS`` maps the recorded estimator name to a factory
taking the ``ConfigRecord``; by default every name
``companion.estimation.estimator_factory.build_estimator`` knows ("truth",
"vision", "cooperative"), built from the recorded ``PipelineConfig`` (whose
``vision`` part holds the camera figures), exactly as the run built it.

Vision input, decided per log from the recorder's metadata:

- ``"frames"``: the log holds every frame the pipeline consumed, lossless
  (``frame_rate_hz="all"``, ``frame_format="png"``). The frames go back in
  and the detector runs again: a changed detector shows up too.
- ``"detections"``: the frames were decimated or JPEG (lossy), so the pixels
  cannot reproduce the run. The recorded detection of each cycle that
  consumed a frame is handed to the estimator in place of the detector's
  output (``RecordedDetections``); the estimator, controller and automaton
  replay exactly, the detector itself is not exercised.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.estimation.estimator_factory import ESTIMATOR_NAMES, build_estimator
from companion.flight_log.config_record import ConfigRecord
from companion.flight_log.log_reader import FlightLog, LogReadError
from companion.flight_log.message_codec import CodecError, to_jsonable
from companion.flight_log.topics import CONFIG
from companion.messages import (
    AttitudeSetpoint,
    CameraFrame,
    Detection,
    LandingFlag,
    ModeTransition,
    RoverState,
    VehicleTelemetry,
)
from companion.pipeline import CycleInputs, LandingPipeline, TargetEstimator

SETPOINT_FIELDS = ("t_s", "roll_rad", "pitch_rad", "yaw_rad", "yaw_rate_radps", "thrust")
_REPLAYED_KINDS = {
    CONFIG,
    "telemetry",
    "flag",
    "rover_state",
    "frame",
    "detection",
    "setpoint",
    "mode_transition",
}

EstimatorFactory = Callable[[ConfigRecord], TargetEstimator]
PipelineFactory = Callable[[ConfigRecord], LandingPipeline]


def _built_by_name(name: str) -> EstimatorFactory:
    return lambda record: build_estimator(name, record.pipeline)


ESTIMATORS: dict[str, EstimatorFactory] = {name: _built_by_name(name) for name in ESTIMATOR_NAMES}
VISION_INPUTS = ("frames", "detections")
_PLACEHOLDER_IMAGE = np.zeros((1, 1, 3), np.uint8)


def vision_input_of(metadata: dict[str, str]) -> str:
    """ "frames" when the log kept every consumed frame losslessly, else "detections"."""
    lossless = metadata.get("frame_rate_hz") == "all" and metadata.get("frame_format") == "png"
    return "frames" if lossless else "detections"


class RecordedDetections:
    """A detector that answers with the log's detections, in order (the ``"detections"`` input).

    Why: with decimated or JPEG frames the pixels cannot reproduce what the
    detector saw; its recorded answers can, bit for bit.
    """

    def __init__(self) -> None:
        self.queued: deque[Detection] = deque()

    def detect(self, frame: CameraFrame) -> Detection:
        if not self.queued:
            raise ReplayError(f"the estimator asked for a detection at t={frame.t_s} the log lacks")
        return self.queued.popleft()


class ReplayError(ValueError):
    """The log cannot be replayed (no config for a UAV, an estimator replay does not know)."""


def default_pipeline(record: ConfigRecord) -> LandingPipeline:
    """The pipeline the recorded run used: its config, and its estimator rebuilt by name."""
    factory = ESTIMATORS.get(record.estimator)
    if factory is None:
        raise ReplayError(
            f"UAV {record.uav_id} ran the {record.estimator!r} estimator, which replay cannot "
            f"rebuild yet (known: {', '.join(sorted(ESTIMATORS))}); register a factory in "
            "companion.flight_log.replay.ESTIMATORS"
        )
    return LandingPipeline(record.pipeline, factory(record))


@dataclass
class Divergence:
    """The first cycle of a UAV whose replayed outputs differ from the recorded ones."""

    t_s: float
    uav_id: int
    cycle: int
    what: str  # "setpoint", "setpoint presence" or "mode transitions"
    recorded: Any
    replayed: Any

    def to_json(self) -> dict[str, Any]:
        return {
            "t_s": self.t_s,
            "uav_id": self.uav_id,
            "cycle": self.cycle,
            "what": self.what,
            "recorded": self.recorded,
            "replayed": self.replayed,
        }


@dataclass
class UavReplay:
    uav_id: int
    estimator: str
    vision_input: str = "frames"
    cycles: int = 0
    setpoints_compared: int = 0
    setpoint_presence_mismatches: int = 0
    transition_mismatches: int = 0
    field_max_abs_diff: dict[str, float] = field(
        default_factory=lambda: dict.fromkeys(SETPOINT_FIELDS, 0.0)
    )
    first_divergence: Divergence | None = None

    @property
    def setpoints_max_abs_diff(self) -> float:
        return max(self.field_max_abs_diff.values())

    @property
    def identical(self) -> bool:
        return (
            self.setpoints_compared > 0
            and self.setpoints_max_abs_diff == 0.0
            and self.setpoint_presence_mismatches == 0
            and self.transition_mismatches == 0
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "uav_id": self.uav_id,
            "estimator": self.estimator,
            "vision_input": self.vision_input,
            "cycles": self.cycles,
            "setpoints_compared": self.setpoints_compared,
            "setpoints_max_abs_diff": self.setpoints_max_abs_diff,
            "setpoint_presence_mismatches": self.setpoint_presence_mismatches,
            "transition_mismatches": self.transition_mismatches,
            "field_max_abs_diff": dict(self.field_max_abs_diff),
            "identical": self.identical,
            "first_divergence": None
            if self.first_divergence is None
            else self.first_divergence.to_json(),
        }


@dataclass
class ReplayReport:
    """What replay found. ``identical``: every setpoint equal bit for bit, the same cycles
    with and without one, the same mode transitions, and at least one setpoint compared."""

    log: list[str]
    log_complete: bool
    cut_at: list[str]
    clock: str
    uavs: list[UavReplay]
    wall_time_s: float
    vision_input: str = "frames"

    @property
    def setpoints_compared(self) -> int:
        return sum(u.setpoints_compared for u in self.uavs)

    @property
    def setpoints_max_abs_diff(self) -> float:
        return max((u.setpoints_max_abs_diff for u in self.uavs), default=0.0)

    @property
    def identical(self) -> bool:
        return bool(self.uavs) and all(u.identical for u in self.uavs)

    @property
    def first_divergence(self) -> Divergence | None:
        found = [u.first_divergence for u in self.uavs if u.first_divergence is not None]
        return min(found, key=lambda d: (d.t_s, d.uav_id), default=None)

    @property
    def field_max_abs_diff(self) -> dict[str, float]:
        return {
            f: max((u.field_max_abs_diff[f] for u in self.uavs), default=0.0)
            for f in SETPOINT_FIELDS
        }

    def to_json(self) -> dict[str, Any]:
        first = self.first_divergence
        return {
            "setpoints_compared": self.setpoints_compared,
            "setpoints_max_abs_diff": self.setpoints_max_abs_diff,
            "identical": self.identical,
            "first_divergence_t_s": None if first is None else first.t_s,
            "first_divergence": None if first is None else first.to_json(),
            "field_max_abs_diff": self.field_max_abs_diff,
            "cycles_replayed": sum(u.cycles for u in self.uavs),
            "log": self.log,
            "log_complete": self.log_complete,
            "cut_at": self.cut_at,
            "clock": self.clock,
            "vision_input": self.vision_input,
            "wall_time_s": self.wall_time_s,
            "uavs": [u.to_json() for u in self.uavs],
        }


@dataclass
class _Cycle:
    """One UAV's recorded cycle as regrouped from the log."""

    seq: int
    t_s: float
    telemetry: VehicleTelemetry | None = None
    flag: LandingFlag | None = None
    rover: RoverState | None = None
    frame: CameraFrame | None = None
    detection: Detection | None = None
    setpoint: AttitudeSetpoint | None = None
    transitions: list[ModeTransition] = field(default_factory=list)

    def add(self, kind: str, message: Any) -> None:
        if kind == "mode_transition":
            self.transitions.append(message)
        else:
            setattr(self, {"rover_state": "rover"}.get(kind, kind), message)


def _abs_diff(a: float, b: float) -> float:
    if a == b or (math.isnan(a) and math.isnan(b)):
        return 0.0
    return abs(a - b) if math.isfinite(a - b) else math.inf


class _UavReplayer:
    """Drives one UAV's rebuilt pipeline and keeps the score."""

    def __init__(self, record: ConfigRecord, factory: PipelineFactory, vision_input: str) -> None:
        self.score = UavReplay(record.uav_id, record.estimator, vision_input)
        self.vision_input = vision_input
        self.restart(record, factory)

    def restart(self, record: ConfigRecord, factory: PipelineFactory) -> None:
        """A fresh pipeline, as the companion starts one for every engagement; the score goes on."""
        self.pipeline = factory(record)
        self.detections: RecordedDetections | None = None
        vision_input = self.vision_input
        estimator = self.pipeline.estimator
        if vision_input == "detections" and hasattr(estimator, "detector"):
            self.detections = RecordedDetections()
            estimator.detector = self.detections

    def _frame(self, cycle: _Cycle) -> CameraFrame | None:
        """What goes in as this cycle's frame: the recorded one, or a stand-in for its detection."""
        if self.detections is None:
            return cycle.frame
        if cycle.detection is None:
            return None  # no frame was consumed this cycle
        self.detections.queued.append(cycle.detection)
        return CameraFrame(cycle.detection.t_s, _PLACEHOLDER_IMAGE, 0)

    def _diverged(self, cycle: _Cycle, what: str, recorded: Any, replayed: Any) -> None:
        if self.score.first_divergence is None:
            self.score.first_divergence = Divergence(
                cycle.t_s, self.score.uav_id, cycle.seq, what, recorded, replayed
            )

    def run(self, cycle: _Cycle) -> None:
        if cycle.telemetry is None:
            raise ReplayError(f"UAV {self.score.uav_id} cycle {cycle.seq} has no telemetry")
        frame = self._frame(cycle)
        out = self.pipeline.step(CycleInputs(cycle.telemetry, cycle.flag, frame, cycle.rover))
        score = self.score
        score.cycles += 1
        recorded, replayed = cycle.setpoint, out.setpoint
        if (recorded is None) != (replayed is None):
            score.setpoint_presence_mismatches += 1
            self._diverged(
                cycle,
                "setpoint presence",
                None if recorded is None else to_jsonable(recorded),
                None if replayed is None else to_jsonable(replayed),
            )
        elif recorded is not None and replayed is not None:
            score.setpoints_compared += 1
            differs = False
            for name in SETPOINT_FIELDS:
                diff = _abs_diff(getattr(recorded, name), getattr(replayed, name))
                if diff > score.field_max_abs_diff[name]:
                    score.field_max_abs_diff[name] = diff
                differs = differs or diff != 0.0
            if differs:
                self._diverged(cycle, "setpoint", to_jsonable(recorded), to_jsonable(replayed))
        if tuple(cycle.transitions) != out.transitions:
            score.transition_mismatches += 1
            self._diverged(
                cycle,
                "mode transitions",
                [to_jsonable(t) for t in cycle.transitions],
                [to_jsonable(t) for t in out.transitions],
            )


def replay(
    path: str | Path,
    *,
    pipeline_factory: PipelineFactory | None = None,
    vision_input: str | None = None,
) -> ReplayReport:
    """Feed every recorded cycle of the log at ``path`` through a rebuilt pipeline.

    ``pipeline_factory`` builds each UAV's pipeline from its ``ConfigRecord``
    (default: ``default_pipeline``); pass one that changes the config to see
    how a change would have flown against the same inputs. ``vision_input``
    ("frames" or "detections") overrides what the log's metadata decides.
    """
    started = time.perf_counter()
    factory = pipeline_factory or default_pipeline
    log = FlightLog(Path(path))
    if vision_input is None:
        vision_input = vision_input_of(log.metadata)
    elif vision_input not in VISION_INPUTS:
        raise ReplayError(f"vision_input must be one of {VISION_INPUTS}, got {vision_input!r}")
    configs: dict[int, ConfigRecord] = {}
    replayers: dict[int, _UavReplayer] = {}
    open_cycles: dict[int, _Cycle] = {}

    def finish(uav_id: int, cycle: _Cycle) -> None:
        replayer = replayers.get(uav_id)
        if replayer is None:
            if uav_id not in configs:
                raise ReplayError(f"{path}: UAV {uav_id} has cycles but no /config/uav{uav_id}")
            replayer = replayers[uav_id] = _UavReplayer(configs[uav_id], factory, vision_input)
        replayer.run(cycle)

    try:
        for item in log.messages(_REPLAYED_KINDS):
            uav_id = item.channel.uav_id
            assert uav_id is not None
            if item.channel.kind == CONFIG:
                known = configs.get(uav_id)
                if known is not None and item.message.engagement != known.engagement:
                    # A new engagement: the companion built a fresh pipeline here.
                    if uav_id in open_cycles:
                        finish(uav_id, open_cycles.pop(uav_id))
                    if uav_id in replayers:
                        replayers[uav_id].restart(item.message, factory)
                if known is None or item.message.engagement != known.engagement:
                    configs[uav_id] = item.message
                continue
            cycle = open_cycles.get(uav_id)
            if cycle is None or cycle.seq != item.sequence:
                if cycle is not None:
                    finish(uav_id, cycle)
                cycle = open_cycles[uav_id] = _Cycle(item.sequence, item.t_s)
            cycle.add(item.channel.kind, item.message)
        for uav_id, cycle in open_cycles.items():
            finish(uav_id, cycle)
    except CodecError as error:
        raise ReplayError(f"{path}: a message does not decode ({error})") from error
    return ReplayReport(
        log=[str(p) for p in log.paths],
        log_complete=log.complete,
        cut_at=[f"{s.path.name}: {s.cut_at}" for s in log.segments if s.cut_at],
        clock=log.metadata.get("clock", "unknown"),
        uavs=[replayers[k].score for k in sorted(replayers)],
        wall_time_s=time.perf_counter() - started,
        vision_input=vision_input,
    )


def format_report(report: ReplayReport) -> str:
    status = "IDENTICAL" if report.identical else "DIFFERENT"
    lines = [
        f"replay of {', '.join(report.log)} [{'complete' if report.log_complete else 'cut short'}"
        f", clock: {report.clock}]: {status} — {report.setpoints_compared} setpoints compared, "
        f"max |diff| {report.setpoints_max_abs_diff:.3g}, {report.wall_time_s:.2f} s wall"
    ]
    lines += [f"  log cut at {c}" for c in report.cut_at]
    for u in report.uavs:
        lines.append(
            f"  UAV {u.uav_id} ({u.estimator}, from {u.vision_input}): {u.cycles} cycles, "
            f"{u.setpoints_compared} setpoints, max |diff| {u.setpoints_max_abs_diff:.3g}, "
            f"{u.setpoint_presence_mismatches} presence and {u.transition_mismatches} "
            "transition mismatches"
        )
        d = u.first_divergence
        if d is not None:
            lines.append(f"    first divergence at t={d.t_s:.3f} s (cycle {d.cycle}): {d.what}")
    return "\n".join(lines)


def add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    """``companion replay``'s arguments, shared by ``python -m companion`` and ``replay_main``."""
    parser.add_argument("log", help="an .mcap flight log (or the first segment of a rotated one)")
    parser.add_argument("--json", dest="json_out", help="write the replay report as JSON here")
    parser.add_argument("--plot", dest="plot_out", help="draw the log's figure to this PNG")
    parser.add_argument(
        "--vision-input",
        choices=VISION_INPUTS,
        help="feed the recorded frames or the recorded detections (default: what the log allows)",
    )


EXIT_IDENTICAL, EXIT_DIFFERENT, EXIT_UNREADABLE = 0, 1, 2


def run_replay(args: argparse.Namespace) -> int:
    """Replay, print the report, write the JSON and the plot.

    Exit status: 0 when the replay is identical, 1 when it differs (or
    compared no setpoint), 2 when the log cannot be read or replayed (missing,
    not MCAP, no config, an estimator this build does not know).
    """
    try:
        report = replay(args.log, vision_input=args.vision_input)
    except (LogReadError, ReplayError) as error:
        print(f"companion replay: {error}", file=sys.stderr)
        return EXIT_UNREADABLE
    print(format_report(report))
    if args.json_out:
        out = Path(args.json_out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report.to_json(), indent=2) + "\n")
    if args.plot_out:
        from companion.flight_log.log_plots import render_log_plot

        render_log_plot(args.log, args.plot_out)
    return EXIT_IDENTICAL if report.identical else EXIT_DIFFERENT


def replay_main(argv: Sequence[str] | None = None) -> int:
    """``companion replay LOG [--json OUT] [--plot PNG]``: exit 0 identical, 1 not, 2 unreadable."""
    parser = argparse.ArgumentParser(
        prog="companion replay",
        description="feed a flight log's recorded inputs through the pipeline, compare setpoints",
    )
    add_replay_arguments(parser)
    return run_replay(parser.parse_args(argv))
