"""hil end to end: rover daemon and companion as real processes, MAVSDK, the UDP radio.

One run, bounded: the paper's Fig. 6a scenario with the truth estimator
(the rover state as heard over the radio link), in real time. It must land
on the pad as fast mode does, score it the same way, and leave no process
behind.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from companion.flight_log import FlightLog

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.timeout(90)
def test_hil_lands_through_mavsdk_and_scores_like_fast_mode(tmp_path):
    out = tmp_path / "hil.json"
    scenario = ROOT / "scenarios/paper-6a-straight-1mps.toml"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "emulator",
            "run",
            str(scenario),
            "--mode",
            "hil",
            "--estimator",
            "truth",
            "--json",
            str(out),
            "--log",
            str(tmp_path / "logs"),
        ],
        capture_output=True,
        text=True,
        timeout=80,
        cwd=ROOT,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    result = json.loads(out.read_text())
    assert result["mode"] == "hil" and result["success"]
    (uav,) = result["uavs"]
    assert uav["landed"] and uav["outcome"] == "landed"
    assert uav["touchdown_error_m"] < 0.25
    assert uav["touchdown_rel_speed_mps"] <= 1.0
    assert uav["companion_exit_status"] == 0  # landed, disarmed, mission complete
    assert uav["setpoints_received"] > 200
    assert result["rover_daemon_exit_status"] == 0  # stopped by SIGTERM, cleanly
    # Measured, not a benchmark: a loaded machine stretches the tail (README quotes the
    # figures of an unloaded run); this only says the stream was never stuck.
    assert 0 < result["setpoint_latency_p50_ms"] <= result["setpoint_latency_p99_ms"] < 500
    assert result["landing_order"] == [1]
    # Each companion recorded its own flight; it replays to the same setpoints.
    (log,) = result["flight_logs"]
    replayed = subprocess.run(
        [sys.executable, "-m", "companion", "replay", log, "--json", str(tmp_path / "r.json")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert replayed.returncode == 0, replayed.stdout + replayed.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["identical"] and report["setpoints_compared"] > 200
    # The emulator's ground truth of the same run, in a log of its own.
    truth = FlightLog(Path(result["truth_log"]))
    kinds = {item.channel.kind for item in truth.messages()}
    assert truth.complete and kinds == {"truth_rover", "truth_uav"}
