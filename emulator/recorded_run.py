"""Fast mode, recorded: ``emulator run --log`` writes the run to a flight log (MCAP).

Why a subclass and not a flag inside ``FastRun``: recording is an edge (it
writes files), and the fast runner stays a pure function of its scenario.
The two hooks it needs already exist in ``FastRun``:

- each UAV's ``cycle.new_pipeline`` factory, whose pipelines (one per
  engagement) are wrapped in a ``RecordingPipeline`` (config once, then
  every cycle's inputs and outputs);
- ``_landing_flag(rover)``, called once per control cycle before any UAV
  steps, where the emulator's ground truth (the rover and every airframe as
  they really are) is recorded, on the same simulated clock as the cycles.

The clock of the log is the emulator's simulated time (seconds since the
run's start, as ns in MCAP ``log_time``); the metadata says so.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from companion.flight_log import FlightRecorder, RecordingPipeline
from companion.flight_log.foxglove_view import MapOrigin
from companion.flight_log.log_line_handler import transition_record
from companion.flight_log.recorder import LogSink
from companion.messages import LandingFlag, RoverState
from companion.pipeline import CycleInputs, CycleOutputs, LandingPipeline
from emulator.fast_runner import CAMERA_ESTIMATORS, FastRun, RunTrace
from emulator.fast_uav import EmulatedUav
from emulator.mavlink_frames import GeodeticOrigin
from emulator.result import RunResult
from emulator.scenario import Scenario

SIM_CLOCK = "sim: the emulator's simulated time in s since the run's start (fast mode)"
_SITL_HOME = GeodeticOrigin()
EMULATOR_MAP_ORIGIN = MapOrigin(
    _SITL_HOME.latitude_deg, _SITL_HOME.longitude_deg, _SITL_HOME.altitude_amsl_m
)
"""The emulated PX4's world origin (PX4 SITL's home), where the Map panel puts the run."""


class _FastRecordingPipeline(RecordingPipeline):
    """Records each cycle and, as the service would log it, each mode switch (``/log``)."""

    def step(self, inputs: CycleInputs) -> CycleOutputs:
        outputs = super().step(inputs)
        for transition in outputs.transitions:
            self.recorder.record_log_line(transition_record(transition), transition.t_s)
        return outputs


class RecordedFastRun(FastRun):
    """A ``FastRun`` whose pipelines and ground truth go to ``recorder`` every control cycle.

    ``pace``: with a live view, fly at this many times real time (1: as it
    would happen) so a person can watch; None flies as fast as the machine
    allows. Pacing only waits between cycles: the results are the same.
    """

    def __init__(
        self,
        scenario: Scenario,
        recorder: FlightRecorder,
        estimator: str | None = None,
        *,
        pace: float | None = None,
    ) -> None:
        super().__init__(scenario, estimator)
        self.recorder = recorder
        self.pace = pace
        self._wall_start_s: float | None = None
        for uav in self.uavs:
            uav.cycle.new_pipeline = self._recorded(uav)  # type: ignore[method-assign]

    def _recorded(self, uav: EmulatedUav) -> Callable[[], LandingPipeline]:
        """This UAV's pipeline factory, recording each pipeline (one per engagement)."""
        new, cycle = uav.cycle.new_pipeline, uav.cycle

        def recorded() -> LandingPipeline:
            engagement = cycle.supervisor.engagements
            return _FastRecordingPipeline(new(), self.recorder, engagement)  # type: ignore[return-value]

        return recorded

    def _wait_for_wall_clock(self, t_s: float) -> None:
        if self.pace is None:
            return
        now = time.monotonic()
        if self._wall_start_s is None:
            self._wall_start_s = now - t_s / self.pace
        delay = self._wall_start_s + t_s / self.pace - now
        if delay > 0:
            time.sleep(delay)

    def _landing_flag(self, rover: RoverState) -> LandingFlag:
        self._wait_for_wall_clock(rover.t_s)
        truth = {u.spec.id: u.autopilot.airframe.telemetry(rover.t_s) for u in self.uavs}
        self.recorder.record_truth(rover.t_s, rover=rover, uavs=truth)
        return super()._landing_flag(rover)


def recorder_for_run(
    path: str | Path | None,
    estimator: str,
    *,
    frame_rate_hz: float | None = 5.0,
    max_bytes: int | None = None,
    clock_description: str = SIM_CLOCK,
    live: LogSink | None = None,
) -> FlightRecorder:
    """The recorder ``emulator run --log`` (and ``--live``) uses; ``path`` None: live only.

    ``frame_rate_hz`` (default 5) keeps that many JPEG frames per second to
    look at; replay then feeds the recorded detections in place of the
    pixels, which reproduces the estimator, controller and automaton bit for
    bit (``companion.flight_log.replay``). None keeps every frame the
    pipeline consumed, losslessly (PNG), so replay runs the detector too —
    about 0.6 MB per 640×480 frame (18 MB/s at 30 Hz), hence not the default.
    """
    lossless = frame_rate_hz is None and estimator in CAMERA_ESTIMATORS
    return FlightRecorder(
        path,
        clock_description=clock_description,
        frame_rate_hz=frame_rate_hz,
        frame_format="png" if lossless else "jpeg",
        max_bytes=max_bytes,
        geodetic_origin=EMULATOR_MAP_ORIGIN,
        live=live,
    )


def run_fast_recorded(
    scenario: Scenario,
    log_path: str | Path | None,
    estimator: str | None = None,
    *,
    frame_rate_hz: float | None = 5.0,
    max_bytes: int | None = None,
    live: LogSink | None = None,
    pace: float | None = None,
) -> tuple[RunResult, RunTrace, list[Path]]:
    """Fly ``scenario`` in fast mode recording to ``log_path``; returns (result, trace, files).

    ``live``: a second sink (the Foxglove live view), ``pace``: see
    ``RecordedFastRun``. The log is closed (summary and indexes written)
    before this returns, also when the run raises. ``files`` is empty when
    recording failed (a full disk, an unwritable folder) or was not asked
    for: the flight was flown regardless.
    """
    chosen = estimator or scenario.estimator
    recorder = recorder_for_run(
        log_path, chosen, frame_rate_hz=frame_rate_hz, max_bytes=max_bytes, live=live
    )
    try:
        result, trace = RecordedFastRun(scenario, recorder, estimator, pace=pace).run()
    finally:
        recorder.close()
    files = [p for p in recorder.paths if p.exists()]
    return result, trace, files
