"""End to end in fast mode: the scenario suite lands with the truth estimator, deterministically."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from emulator.fast_runner import run_fast
from emulator.scenario_loader import load_scenario

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((REPO / "scenarios").glob("*.toml"))
SINGLE_UAV = [p for p in SCENARIOS if len(load_scenario(p).uavs) == 1]
SPEC_KEYS = {
    "scenario",
    "mode",
    "success",
    "sim_time_s",
    "wall_time_s",
    "landing_order",
    "min_separation_m",
    "uavs",
}
UAV_KEYS = {
    "id",
    "landed",
    "touchdown_offset_m",
    "touchdown_error_m",
    "touchdown_rel_speed_mps",
    "time_to_land_s",
}


def _without_wall_time(result) -> dict:
    data = result.to_json()
    data.pop("wall_time_s")
    return data


@pytest.mark.parametrize("path", SINGLE_UAV, ids=[p.stem for p in SINGLE_UAV])
def test_every_single_uav_scenario_lands_with_the_truth_estimator(path):
    result, _ = run_fast(load_scenario(path), "truth")
    uav = result.uavs[0]
    assert uav.landed, (path.stem, uav)
    assert uav.outcome == "landed"
    assert max(abs(v) for v in uav.touchdown_offset_m) <= 0.5
    assert uav.touchdown_rel_speed_mps <= 1.0


def test_same_seed_gives_the_same_result_and_the_seed_matters():
    base = load_scenario(REPO / "scenarios/paper-6b-straight-2mps.toml")
    gusty = dataclasses.replace(
        base, disturbance=dataclasses.replace(base.disturbance, gust_std_mps=1.0)
    )
    first, _ = run_fast(gusty, "truth")
    second, _ = run_fast(gusty, "truth")
    assert _without_wall_time(first) == _without_wall_time(second)
    other, _ = run_fast(dataclasses.replace(gusty, seed=1), "truth")
    assert _without_wall_time(other) != _without_wall_time(first)


def test_two_uavs_land_one_after_the_other():
    result, trace = run_fast(
        load_scenario(REPO / "scenarios/paper-9a-two-uav-straight.toml"), "truth"
    )
    assert result.success
    assert result.landing_order == [1, 2]
    assert result.min_separation_m is not None and result.min_separation_m >= 2.0
    first, second = (trace.uavs[i] for i in (1, 2))
    land_1 = [t for t, m in zip(first.t_s, first.mode, strict=True) if m == "land"]
    land_2 = [t for t, m in zip(second.t_s, second.mode, strict=True) if m == "land"]
    assert max(land_1) < min(land_2)  # never two UAVs in LAND at once


def _cli(*args, cwd=REPO):
    return subprocess.run(
        [sys.executable, "-m", "emulator", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_cli_run_writes_json_with_the_contract_keys_and_a_plot(tmp_path):
    out_json, out_png = tmp_path / "r.json", tmp_path / "r.png"
    proc = _cli(
        "run",
        "scenarios/paper-6a-straight-1mps.toml",
        "--estimator",
        "truth",
        "--json",
        str(out_json),
        "--plot",
        str(out_png),
    )
    assert proc.returncode == 0, proc.stderr
    assert "SUCCESS" in proc.stdout
    data = json.loads(out_json.read_text())
    assert data.keys() >= SPEC_KEYS
    assert data["mode"] == "fast" and data["success"] is True
    assert data["min_separation_m"] is None
    assert data["uavs"][0].keys() >= UAV_KEYS
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_exits_1_when_a_uav_does_not_land(tmp_path):
    text = (REPO / "scenarios/paper-6a-straight-1mps.toml").read_text()
    short = tmp_path / "short.toml"
    short.write_text(text.replace("max_time_s = 120", "max_time_s = 3"))
    out_json = tmp_path / "r.json"
    proc = _cli("run", str(short), "--estimator", "truth", "--json", str(out_json))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    data = json.loads(out_json.read_text())
    assert data["success"] is False and data["uavs"][0]["landed"] is False
    assert "max_time_s" in data["uavs"][0]["reason"]


def test_cli_exits_2_naming_file_and_key_on_a_bad_scenario(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((REPO / "scenarios/paper-6a-straight-1mps.toml").read_text() + "\nspeed = 3\n")
    proc = _cli("run", str(bad))
    assert proc.returncode == 2
    assert "bad.toml" in proc.stderr and "speed" in proc.stderr
