"""Campaigns on dask.distributed: a LocalCluster and a separately started scheduler + worker.

Proves the acceptance points of issue 8 on tiny campaigns (20 s scenarios,
a handful of runs): outputs and summary.json (SPEC §5.4), identical results
whichever cluster flies them, resume flying only the missing runs, and runs
that raise or crash recorded without stopping the campaign.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import cloudpickle
import pytest

from emulator.__main__ import main
from emulator.campaign.command import run_campaign
from emulator.campaign.execution import fly
from emulator.loopback_ports import free_tcp_port

BASE = """
name = "tiny"
seed = 0
max_time_s = 20
estimator = "truth"

[rover]
speed_mps = 2.0
path = { kind = "straight", heading_deg = 0 }

[[uav]]
id = 1
offset_m = [-8, 0, 10]
"""

# 2 speeds x 2 seeds; the sine at 6 m/s does not land within 20 s, so the
# summary has both outcomes.
CAMPAIGN = """
base = "base.toml"
seeds = 2
[sweep]
"rover.speed_mps" = [2.0, 6.0]
"rover.path" = [{ kind = "straight" }, { kind = "sine", amplitude_m = 3, wavelength_m = 20 }]
"""

BIN = Path(sys.executable).parent


@pytest.fixture
def campaign(tmp_path: Path) -> Path:
    (tmp_path / "base.toml").write_text(BASE)
    path = tmp_path / "campaign.toml"
    path.write_text(CAMPAIGN)
    return path


def _free_port() -> int:
    return free_tcp_port()


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def _start(args: list[str], log: Path, env: dict[str, str]) -> subprocess.Popen[bytes]:
    with log.open("wb") as err:  # the child keeps its own copy of the descriptor
        return subprocess.Popen(
            [str(BIN / "dask"), *args], env=env, stdout=subprocess.DEVNULL, stderr=err
        )


@pytest.fixture(scope="module")
def scheduler_address(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A `dask scheduler` and one `dask worker`, started as subprocesses on loopback."""
    work = tmp_path_factory.mktemp("dask")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    # A run that kills its worker is given up at once, and a worker holds one task at a
    # time, so exactly that run (and no bystander) is recorded as crashed.
    env = {
        **os.environ,
        "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0",
        "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0",
    }
    procs: list[subprocess.Popen[bytes]] = []
    try:
        scheduler_file = work / "scheduler.json"
        scheduler_args = ["scheduler", "--host", "127.0.0.1", "--port", str(port)]
        scheduler_args += ["--no-dashboard", "--dashboard-address", "127.0.0.1:0"]
        scheduler_args += ["--scheduler-file", str(scheduler_file)]
        procs.append(_start(scheduler_args, work / "scheduler.log", env))
        deadline = time.monotonic() + 60
        while not scheduler_file.exists():
            assert time.monotonic() < deadline, (work / "scheduler.log").read_text()
            time.sleep(0.2)
        worker_args = ["worker", address, "--host", "127.0.0.1", "--nthreads", "1"]
        worker_args += ["--no-dashboard", "--dashboard-address", "127.0.0.1:0"]
        worker_args += ["--local-directory", str(work)]
        procs.append(_start(worker_args, work / "worker.log", env))
        yield address
    finally:
        for proc in reversed(procs):
            _stop(proc)


def _rows(out: Path) -> str:
    return (out / "runs.csv").read_text()


def test_local_cluster_campaign_writes_table_summary_and_plots(campaign, tmp_path, capsys):
    out = tmp_path / "local"
    with pytest.raises(SystemExit) as info:
        main(["campaign", str(campaign), "--workers", "2", "--out", str(out), "--no-progress"])
    assert info.value.code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 8 and summary["complete"]
    assert summary["succeeded"] + summary["failed"] == 8
    assert 0 < summary["succeeded"] < 8
    assert summary["success_rate"] == summary["succeeded"] / 8
    lo, hi = summary["success_rate_wilson95"]
    assert lo < summary["success_rate"] < hi
    assert len(summary["cells"]) == 4
    assert all(c["runs"] == 2 and c["wilson95_lo"] <= c["wilson95_hi"] for c in summary["cells"])
    assert [p["value"] for p in summary["by_parameter"]["rover.speed_mps"]] == [2.0, 6.0]
    assert summary["throughput"]["sessions"][0]["workers"] == 2
    assert summary["throughput"]["runs_per_s_by_workers"]["2"] > 0
    for name in (
        "runs.csv",
        "summary.csv",
        "summary.md",
        "success_rate.png",
        "touchdown_error.png",
    ):
        assert (out / name).stat().st_size > 0
    assert len(list((out / "runs").glob("*.json"))) == 8
    assert "throughput with 2 worker(s)" in capsys.readouterr().out


def test_external_scheduler_gives_identical_results_and_resume_flies_only_missing(
    campaign, tmp_path, scheduler_address
):
    local = tmp_path / "local"
    run_campaign(campaign, out=local, workers=1)
    remote = tmp_path / "remote"
    report = run_campaign(campaign, out=remote, scheduler=scheduler_address)
    assert report["throughput"]["sessions"][0]["scheduler"] == scheduler_address
    assert _rows(remote) == _rows(local)

    # A killed campaign leaves some records; the next invocation flies only the others.
    records = sorted((remote / "runs").glob("*.json"))
    for path in records[:3]:
        path.unlink()
    report = run_campaign(campaign, out=remote, scheduler=scheduler_address)
    assert report["throughput"]["sessions"][-1]["runs"] == 3
    assert _rows(remote) == _rows(local)

    # Nothing missing: no cluster needed, no session added, same table.
    report = run_campaign(campaign, out=remote, scheduler="tcp://127.0.0.1:1")
    assert len(report["throughput"]["sessions"]) == 2
    assert _rows(remote) == _rows(local)


def _raise_or_crash(scenario: Mapping[str, Any], source: str, run_id: str) -> dict[str, Any]:
    """Raises for one variant and kills its worker process for another."""
    speed = scenario["rover"]["speed_mps"]
    path = scenario["rover"]["path"]["kind"]
    if speed == 6.0 and path == "sine" and scenario["seed"] == 1:
        os._exit(3)
    if speed == 2.0 and path == "sine":
        raise RuntimeError("injected failure")
    return fly(scenario, source, run_id)


def test_runs_that_raise_or_crash_are_recorded_and_the_campaign_completes(campaign, tmp_path):
    # Workers must receive this test's function by value: they cannot import tests/. (On a
    # LocalCluster: its scheduler runs in this process, where the module is importable.)
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        # Other scenarios than the other tests' (19 s, not 20 s): other run ids and dask keys.
        (campaign.parent / "base.toml").write_text(
            BASE.replace("max_time_s = 20", "max_time_s = 19")
        )
        out = tmp_path / "faulty"
        report = run_campaign(campaign, out=out, workers=1, task=_raise_or_crash)
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    assert report["complete"] and report["runs"] == 8
    assert report["errored"] == 2 and report["crashed"] == 1
    records = [json.loads(p.read_text()) for p in (out / "runs").glob("*.json")]
    statuses = sorted(r["status"] for r in records)
    assert statuses.count("error") == 2 and statuses.count("crashed") == 1
    assert all("injected failure" in r["error"] for r in records if r["status"] == "error")
    assert next(r for r in records if r["status"] == "crashed")["result"] is None

    # --retry-failed flies exactly those three again, now with the real task.
    report = run_campaign(campaign, out=out, workers=1, retry_failed=True)
    assert report["throughput"]["sessions"][-1]["runs"] == 3
    assert report["errored"] == 0 and report["crashed"] == 0


def test_throughput_sums_sessions_per_worker_count(tmp_path):
    from emulator.campaign.statistics import throughput

    sessions = [
        {"workers": 1, "runs": 10, "wall_time_s": 5.0},
        {"workers": 1, "runs": 10, "wall_time_s": 15.0},
        {"workers": 2, "runs": 30, "wall_time_s": 10.0},
        {"workers": 2, "runs": 0, "wall_time_s": 1.0},
    ]
    assert throughput(sessions)["runs_per_s_by_workers"] == {"1": 1.0, "2": 3.0}


def test_wilson_interval_matches_the_closed_form():
    from emulator.campaign.statistics import wilson

    # Wilson (1927): (p + z²/2n ± z·sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n), z = 1.959964.
    z, n, k = 1.959963984540054, 40, 31
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * ((p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5) / (1 + z * z / n)
    lo, hi = wilson(k, n)
    assert lo == pytest.approx(centre - half, abs=1e-12)
    assert hi == pytest.approx(centre + half, abs=1e-12)
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == pytest.approx(1.0)


def test_killed_campaign_keeps_its_records_and_resume_flies_only_the_rest(campaign, tmp_path):
    campaign.write_text(CAMPAIGN.replace("seeds = 2", "seeds = 12"))  # 48 runs
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "emulator", "campaign", str(campaign), "--workers", "1"]
    command += ["--out", str(out), "--no-progress"]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while len(list((out / "runs").glob("*.json"))) < 5:
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 1  # interrupted, not failed
    finally:
        _stop(proc)
    kept = len(list((out / "runs").glob("*.json")))
    assert 5 <= kept < 48
    partial = json.loads((out / "summary.json").read_text())
    assert not partial["complete"] and partial["runs"] == kept

    report = run_campaign(campaign, out=out, workers=1)
    assert report["complete"] and report["runs"] == 48
    assert report["throughput"]["sessions"][-1]["runs"] == 48 - kept
