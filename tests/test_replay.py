"""Replay: a recorded landing replays to identical setpoints, a changed controller shows
where it diverges, and a recorder killed with SIGKILL leaves a log that replays to the kill."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from test_flight_log import SINGLE_UAV, TWO_UAV, record_run

from companion.estimation.truth import TruthEstimator
from companion.flight_log import (
    ESTIMATORS,
    FlightLog,
    FlightRecorder,
    ReplayError,
    default_pipeline,
    replay,
    replay_main,
)
from companion.messages import FlightMode
from emulator.fast_runner import pipeline_config
from emulator.recorded_run import RecordedFastRun
from emulator.scenario_loader import load_scenario

REQUIRED_KEYS = {"setpoints_compared": int, "setpoints_max_abs_diff": float, "identical": bool}


@pytest.fixture(scope="module")
def landing_log(tmp_path_factory) -> Path:
    """Two UAVs land in turn, take off and fly to their goals (truth estimator)."""
    path = tmp_path_factory.mktemp("replay") / "landing.mcap"
    result, _ = record_run(path, TWO_UAV)
    assert result.success and result.landing_order == [1, 2]
    return path


def test_a_recorded_landing_replays_to_identical_setpoints(landing_log):
    report = replay(landing_log)
    recorded = sum(1 for _ in FlightLog(landing_log).messages({"setpoint"}))
    assert report.identical
    assert report.setpoints_compared == recorded > 1000
    assert report.setpoints_max_abs_diff == 0.0
    assert report.first_divergence is None
    data = report.to_json()
    for key, kind in REQUIRED_KEYS.items():
        assert type(data[key]) is kind, key
    assert data["first_divergence_t_s"] is None
    assert [u["uav_id"] for u in data["uavs"]] == [1, 2]
    assert all(u["transition_mismatches"] == 0 for u in data["uavs"])
    json.dumps(data, allow_nan=False)


def _with_controller(record, **changes):
    """The recorded pipeline, with controller config fields changed (nested via dicts)."""
    controller = record.pipeline.controller
    for name, value in changes.items():
        if isinstance(value, dict):
            value = dataclasses.replace(getattr(controller, name), **value)
        controller = dataclasses.replace(controller, **{name: value})
    pipeline = dataclasses.replace(record.pipeline, controller=controller)
    return default_pipeline(dataclasses.replace(record, pipeline=pipeline))


def test_a_changed_controller_weight_is_reported_with_where_it_diverged(landing_log):
    scale_xy = 1.01 * record_scale_xy(landing_log)
    report = replay(
        landing_log, pipeline_factory=lambda r: _with_controller(r, weights={"scale_xy": scale_xy})
    )
    assert not report.identical
    assert report.setpoints_max_abs_diff > 0.0
    first = report.first_divergence
    assert first is not None and first.what == "setpoint"
    # Q(X) acts at once: on the first cycle of the engagement (the pilot's switch at 0.04 s).
    assert first.cycle == 0
    assert report.to_json()["first_divergence_t_s"] == first.t_s < 0.1
    assert first.recorded != first.replayed
    fields = report.field_max_abs_diff
    assert fields["t_s"] == 0.0  # same cycles, same stamps
    assert fields["pitch_rad"] > 0.0 or fields["roll_rad"] > 0.0


def record_scale_xy(path: Path) -> float:
    return FlightLog(path).configs()[1].pipeline.controller.weights.scale_xy


def test_a_change_that_only_acts_while_landing_diverges_at_the_first_land_cycle(landing_log):
    first_land = min(
        item.t_s
        for item in FlightLog(landing_log).messages({"mode_transition"})
        if item.message.to_mode is FlightMode.LAND
    )
    report = replay(
        landing_log, pipeline_factory=lambda r: _with_controller(r, cone={"capture_radius_m": 0.3})
    )
    assert not report.identical
    assert report.first_divergence is not None
    # Not before LAND; the first LAND cycle starts the height reference where the UAV is,
    # so the cone (and its capture radius) first matters one control period later.
    assert first_land < report.first_divergence.t_s <= first_land + 0.021
    assert report.first_divergence.uav_id == 1


def test_replay_command_writes_the_json_and_the_plot_and_exits_0_when_identical(
    tmp_path, landing_log, capsys
):
    from matplotlib.image import imread

    out_json, out_png = tmp_path / "out" / "replay.json", tmp_path / "out" / "replay.png"
    code = replay_main([str(landing_log), "--json", str(out_json), "--plot", str(out_png)])
    assert code == 0
    data = json.loads(out_json.read_text())
    for key, kind in REQUIRED_KEYS.items():
        assert type(data[key]) is kind, key
    assert data["identical"] is True
    assert imread(out_png).shape[0] > 500
    assert "IDENTICAL" in capsys.readouterr().out


def test_replay_command_exits_1_when_the_build_flew_differently_from_its_log(tmp_path, capsys):
    """The log's config says one thing, the pipeline that flew ran another (a changed build)."""
    path = tmp_path / "lying.mcap"
    scenario = load_scenario(SINGLE_UAV)
    recorder = FlightRecorder(path, clock_description="sim")
    logged = pipeline_config(scenario.uavs[0], scenario)
    softer = dataclasses.replace(logged.controller.descent, touchdown_speed_mps=0.3)
    recorder.record_config(1, logged, estimator="truth")  # replay builds from the first config
    run = RecordedFastRun.__new__(RecordedFastRun)
    flown = dataclasses.replace(
        logged, controller=dataclasses.replace(logged.controller, descent=softer)
    )
    _run_with_config(run, scenario, recorder, flown)
    recorder.close()
    assert replay_main([str(path)]) == 1
    assert "DIFFERENT" in capsys.readouterr().out


def _run_with_config(run, scenario, recorder, config) -> None:
    from companion.flight_log import RecordingPipeline
    from companion.pipeline import LandingPipeline

    RecordedFastRun.__init__(run, scenario, recorder, "truth")
    for uav in run.uavs:
        uav.cycle.new_pipeline = lambda: RecordingPipeline(
            LandingPipeline(config, TruthEstimator()), recorder
        )
    assert run.run()[0].success


def test_replay_command_exits_2_on_a_missing_log(tmp_path, capsys):
    assert replay_main([str(tmp_path / "nothing.mcap")]) == 2
    assert "no such log" in capsys.readouterr().err


def test_an_estimator_replay_cannot_rebuild_is_refused_until_a_factory_is_registered(
    tmp_path, monkeypatch
):
    path = tmp_path / "lidar.mcap"
    scenario = load_scenario(SINGLE_UAV)
    recorder = FlightRecorder(path, clock_description="sim")
    recorder.record_config(1, pipeline_config(scenario.uavs[0], scenario), estimator="lidar")
    RecordedFastRun(scenario, recorder, "truth").run()
    recorder.close()
    with pytest.raises(ReplayError, match=r"'lidar' estimator.*ESTIMATORS"):
        replay(path)
    assert replay_main([str(path)]) == 2
    monkeypatch.setitem(ESTIMATORS, "lidar", lambda record: TruthEstimator())
    report = replay(path)
    assert report.identical and report.uavs[0].estimator == "lidar"


# --- SIGKILL -----------------------------------------------------------------------------

KILL_AT_S = 2.0
FLUSH_INTERVAL_S = 0.2


def test_a_recorder_killed_mid_run_leaves_a_log_that_replays_up_to_the_kill(tmp_path):
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen(
        [sys.executable, __file__, "fly-in-real-time", str(path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        last_t = None
        assert child.stdout is not None
        while time.monotonic() < deadline:
            line = child.stdout.readline()
            assert line, f"child ended early: {child.stderr.read() if child.stderr else ''}"
            last_t = float(line.split()[1])
            if last_t >= KILL_AT_S:
                os.kill(child.pid, signal.SIGKILL)
                break
        rest, _ = child.communicate(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL
    for line in rest.splitlines():  # cycles recorded between our read and the kill
        last_t = float(line.split()[1])
    log = FlightLog(path)
    assert not log.complete
    logged = [item.message.t_s for item in log.messages({"telemetry"})]
    assert log.segments[0].cut_at  # known once the scan has reached the cut
    lost_s = last_t - logged[-1]
    print(f"SIGKILL at t={last_t:.3f} s: log ends at t={logged[-1]:.3f} s, lost {lost_s:.3f} s")
    assert 0.0 <= lost_s <= FLUSH_INTERVAL_S + 0.15, lost_s
    with open(path, "rb") as f:  # the standard seeking reader opens it too (atomic_tail)
        standard = [m for _, c, m in make_reader(f).iter_messages() if c.topic == "/uav1/telemetry"]
    assert len(standard) == len(logged)
    report = replay(path)
    assert report.identical
    assert report.setpoints_compared == len(logged) >= 50 * (KILL_AT_S - 0.5)
    assert not report.log_complete and report.to_json()["cut_at"]


class _RealTimeRun(RecordedFastRun):
    """Fast mode slowed to the wall clock, telling the parent each cycle it recorded."""

    def __init__(self, scenario, recorder) -> None:
        super().__init__(scenario, recorder, "truth")
        self.started = time.monotonic()

    def _landing_flag(self, rover):
        delay = self.started + rover.t_s - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        return super()._landing_flag(rover)

    def _control(self, uav, rover, flag):
        super()._control(uav, rover, flag)
        print(f"cycle {rover.t_s!r}", flush=True)


def _fly_in_real_time(path: str) -> None:
    recorder = FlightRecorder(
        path, clock_description="sim, paced to the wall clock", flush_interval_s=FLUSH_INTERVAL_S
    )
    _RealTimeRun(load_scenario(SINGLE_UAV), recorder).run()
    recorder.close()


if __name__ == "__main__":
    if sys.argv[1] == "fly-in-real-time":
        _fly_in_real_time(sys.argv[2])
