"""Every value that could switch safety off, or make a command run for ever, is refused at load.

The cases are the issue 13 findings: each used to end in a traceback, a hang
or a flag trusted for years; each is now one line naming the key (exit 2).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from emulator.scenario_loader import ScenarioError, load_scenario
from rover_link.config_table import ConfigError
from rover_link.daemon_config import load_config

REPO = Path(__file__).resolve().parents[1]
BASE = (REPO / "scenarios/paper-6a-straight-1mps.toml").read_text()
PATH_LINE = 'path = { kind = "straight", heading_deg = 0 }'
STAIRS = 'path = { kind = "staircase", step_length_m = 5, step_width_m = 3, corner_radius_m = 0 }'
TURNS = 'path = { kind = "waypoints", points = [[0, 0], [10, 0], [10, 10]], corner_radius_m = 0 }'


def _more_uavs(n: int) -> str:
    return "".join(f"\n[[uav]]\nid = {i}\noffset_m = [-8, {i}, 10]\n" for i in range(2, n + 2))


SCENARIOS = {
    "rover.speed_mps": BASE.replace("speed_mps = 1.0", "speed_mps = 70.0"),
    "uav[0].id": BASE.replace("id = 1", "id = 300"),
    "rover.path.corner_radius_m": BASE.replace(PATH_LINE, STAIRS),
    "rover.path.corner_radius_m ": BASE.replace(PATH_LINE, TURNS),
    "rover.path.wavelength_m": BASE.replace(
        PATH_LINE, 'path = { kind = "sine", amplitude_m = 5, wavelength_m = 1e-300 }'
    ),
    "sim.physics_dt_s": BASE + "\n[sim]\nphysics_dt_s = 1e-9\n",
    "camera.width_px": BASE + "\n[camera]\nwidth_px = 1000000000\n",
    "uav": BASE + _more_uavs(6),
    "max_time_s": BASE.replace("max_time_s = 120", "max_time_s = 1e9"),
    "max_time_s ": BASE.replace("max_time_s = 120", "max_time_s = 3600").replace(
        "speed_mps = 1.0", "speed_mps = 25.0"
    ),
    "<file>": "a = " + "[" * 5000 + "]" * 5000 + "\n",
}


@pytest.mark.parametrize("key", list(SCENARIOS))
def test_a_scenario_out_of_bounds_is_refused_naming_the_key(tmp_path: Path, key: str) -> None:
    path = tmp_path / "s.toml"
    path.write_text(SCENARIOS[key])
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    assert caught.value.key == key.strip()
    assert "\n" not in str(caught.value)


ROVER = (REPO / "rover_link/examples/rover-emulator.toml").read_text()

CONFIGS = {
    "link.max_age_s": ROVER.replace(
        "max_age_s = 0.5\n\n[broadcast]", "max_age_s = 1e9\n\n[broadcast]"
    ),
    "rover.max_age_s": ROVER.replace(
        "max_age_s = 0.5\n\n[landing]", "max_age_s = 1e9\n\n[landing]"
    ),
    "queue.landing_timeout_s": ROVER.replace("landing_timeout_s = 60", "landing_timeout_s = 1e9"),
    "landing.nope": ROVER.replace('policy = "always"', 'policy = "always"\nnope = 1'),
    "link.key_hex": ROVER.replace('bind = "127.0.0.1:47800"', 'bind = "0.0.0.0:47800"'),
}


@pytest.mark.parametrize("key", list(CONFIGS))
def test_a_rover_config_out_of_bounds_is_refused_naming_the_key(tmp_path: Path, key: str) -> None:
    path = tmp_path / "rover.toml"
    path.write_text(CONFIGS[key])
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    assert any(f"key '{key}'" in line for line in caught.value.errors), caught.value.errors


def test_a_table_that_takes_no_keys_says_so_instead_of_an_empty_list(tmp_path: Path) -> None:
    path = tmp_path / "rover.toml"
    path.write_text(ROVER.replace('policy = "always"', 'policy = "always"\nnope = 1'))
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    (line,) = [e for e in caught.value.errors if "landing.nope" in e]
    assert "known: " in line and "known: )" not in line
    assert "heading_tolerance_deg" in line


def test_a_corrupt_counter_file_is_one_line_not_a_crash_loop(tmp_path: Path) -> None:
    counter = tmp_path / "rover-link.counter"
    counter.write_bytes(b"\x00garbage\xff")
    path = tmp_path / "rover.toml"
    path.write_text(
        ROVER.replace(
            "max_age_s = 0.5\n\n[broadcast]",
            f'max_age_s = 0.5\ncounter_file = "{counter}"\n\n[broadcast]',
        )
    )
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    (line,) = [e for e in caught.value.errors if "link.counter_file" in e]
    assert f"{counter}: not a counter file" in line and "remove it" in line
