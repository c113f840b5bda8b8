"""Campaign files (SPEC §5.4): expansion into seeded runs, and refusal of bad input."""

from __future__ import annotations

from pathlib import Path

import pytest

from emulator.__main__ import main
from emulator.campaign.campaign_file import CampaignError, load_campaign
from emulator.campaign.variants import expand, run_id, runs
from emulator.scenario_loader import ScenarioError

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


def write_campaign(tmp_path: Path, body: str) -> Path:
    (tmp_path / "base.toml").write_text(BASE)
    path = tmp_path / "campaign.toml"
    path.write_text('base = "base.toml"\n' + body)
    return path


def test_sweep_is_a_grid_with_seeds_zero_to_n_in_file_order(tmp_path):
    path = write_campaign(
        tmp_path,
        'seeds = 3\n[sweep]\n"rover.speed_mps" = [1.0, 2.0]\n'
        '"disturbance.wind_mps" = [[0, 0], [0, 3], [1, 1]]\n',
    )
    spec = load_campaign(path)
    variants = expand(spec)
    planned = runs(spec, variants)
    assert len(variants) == 6 and len(planned) == 18
    assert [v.params for v in variants[:2]] == [
        (("rover.speed_mps", 1.0), ("disturbance.wind_mps", [0, 0])),
        (("rover.speed_mps", 1.0), ("disturbance.wind_mps", [0, 3])),
    ]
    assert [r.seed for r in planned[:4]] == [0, 1, 2, 0]
    # The base has no [disturbance] table: the dotted key creates it.
    assert variants[1].scenario["disturbance"] == {"wind_mps": [0, 3]}
    assert planned[4].scenario["seed"] == 1
    assert len({r.run_id for r in planned}) == 18


def test_random_draws_are_a_pure_function_of_the_campaign(tmp_path):
    body = (
        'seeds = 2\nseed = 7\n[sweep]\n"rover.speed_mps" = [1.0, 3.0]\n'
        "[random]\ndraws = 4\n"
        '"disturbance.gust_std_mps" = { uniform = [0.0, 1.5] }\n'
        '"disturbance.pixel_noise_px" = { normal = [1.0, 0.0] }\n'
        '"rover.path" = { choice = [{ kind = "straight" }, { kind = "sine", amplitude_m = 2 }] }\n'
    )
    spec = load_campaign(write_campaign(tmp_path, body))
    first = runs(spec, expand(spec))
    again_spec = load_campaign(tmp_path / "campaign.toml")
    again = runs(again_spec, expand(again_spec))
    assert [r.run_id for r in first] == [r.run_id for r in again]
    assert len(first) == 2 * 4 * 2
    gusts = [dict(r.params)["disturbance.gust_std_mps"] for r in first[::2]]
    assert all(0.0 <= g <= 1.5 for g in gusts)
    # Common random numbers: draw d is the same in every sweep cell.
    assert gusts[:4] == gusts[4:]
    assert {dict(r.params)["disturbance.pixel_noise_px"] for r in first} == {1.0}
    other_seed = load_campaign(write_campaign(tmp_path, body.replace("seed = 7", "seed = 8")))
    assert [r.run_id for r in runs(other_seed, expand(other_seed))] != [r.run_id for r in first]


def test_run_id_names_the_scenario_not_its_position():
    a = {"name": "x", "seed": 1, "rover": {"speed_mps": 2.0}}
    b = {"rover": {"speed_mps": 2.0}, "seed": 1, "name": "x"}
    assert run_id(a) == run_id(b)
    assert run_id(a) != run_id({**a, "seed": 2})


@pytest.mark.parametrize(
    ("body", "key", "expected"),
    [
        ("seeds = 0\n", "seeds", "an integer >= 1"),
        ("bogus = 1\n", "bogus", "one of the keys"),
        ('[sweep]\n"rover.speed_mps" = [1.0, -2.0]\n', 'sweep."rover.speed_mps"[1]', "in [0, 40]"),
        ('[sweep]\n"rover.sped_mps" = [1.0]\n', 'sweep."rover.sped_mps"[0]', "one of the keys"),
        ('[sweep]\n"rover.speed_mps" = []\n', 'sweep."rover.speed_mps"', "non-empty array"),
        ('[sweep]\n"seed" = [1, 2]\n', 'sweep."seed"', "other than seed"),
        ('[sweep]\n"uav[3].offset_m" = [[0, 0, 5]]\n', 'sweep."uav[3].offset_m"', "index below 1"),
        ("[random]\ndraws = 3\n", "random", "at least one distribution"),
        ('[random]\n"rover.speed_mps" = { uniform = [0, 1] }\n', "random.draws", "integer"),
        (
            '[random]\ndraws = 2\n"rover.speed_mps" = { uniform = [3, 1] }\n',
            'random."rover.speed_mps".uniform',
            "lo <= hi",
        ),
        (
            '[random]\ndraws = 2\n"rover.speed_mps" = { gauss = [3, 1] }\n',
            'random."rover.speed_mps"',
            "uniform, normal, choice",
        ),
    ],
)
def test_bad_campaign_is_refused_naming_file_key_and_expectation(tmp_path, body, key, expected):
    path = write_campaign(tmp_path, body)
    with pytest.raises(CampaignError) as info:
        expand(load_campaign(path))
    assert info.value.path == str(path)
    assert info.value.key == key
    assert expected in info.value.expected


def test_cli_exits_2_with_one_line_naming_the_campaign_file(tmp_path, capsys):
    path = write_campaign(tmp_path, '[sweep]\n"rover.speed_mps" = ["fast"]\n')
    with pytest.raises(SystemExit) as info:
        main(["campaign", str(path), "--out", str(tmp_path / "out"), "--no-progress"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"emulator: {path}: key 'sweep.\"rover.speed_mps\"[0]': expected")
    assert len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_broken_base_is_reported_against_the_base_file(tmp_path):
    (tmp_path / "base.toml").write_text(BASE.replace("speed_mps = 2.0", "speed_mps = -1"))
    path = tmp_path / "campaign.toml"
    path.write_text('base = "base.toml"\n')
    with pytest.raises(ScenarioError) as info:
        load_campaign(path)
    assert info.value.path == str(tmp_path / "base.toml")
    assert info.value.key == "rover.speed_mps"
