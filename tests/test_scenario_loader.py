"""The scenario loader accepts the shipped suite and refuses bad files with a useful message."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

from emulator.scenario import (
    CameraSpec,
    DisturbanceSpec,
    LandingPolicySpec,
    SimSpec,
    StraightPath,
    UavSpec,
    VehicleSpec,
    WaypointPath,
)
from emulator.scenario_loader import FILE_KEY, ScenarioError, load_scenario, parse_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
SCENARIO_FILES = sorted(SCENARIOS.glob("*.toml"))

MINIMAL = """\
name = "minimal"

[rover]
path = { kind = "straight" }

[[uav]]
id = 1
offset_m = [-8, 0, 10]
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


def refusal(tmp_path: Path, text: str) -> ScenarioError:
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    error = caught.value
    assert error.path == str(path)
    assert str(error).startswith(f"{path}: ")
    assert "\n" not in str(error)
    return error


def assert_names(error: ScenarioError, key: str, *expected_words: str) -> None:
    message = str(error)
    assert error.key == key
    assert f"key '{key}'" in message
    for word in expected_words:
        assert word in error.expected
        assert word in message


def test_the_suite_has_every_paper_figure_and_the_extras():
    names = {p.stem for p in SCENARIO_FILES}
    for figure in ("6a", "6b", "6c", "6d", "6e", "6f", "8a", "8b", "8c", "8d", "9a", "9b"):
        assert any(n.startswith(f"paper-{figure}-") for n in names), figure
    assert {"paper-10a-two-uav-rectangle", "paper-10b-two-uav-sine"} <= names
    assert {"straight-6mps", "straight-8mps", "straight-10mps"} <= names
    assert {"waypoints-zigzag", "four-uav-straight"} <= names


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=lambda p: p.stem)
def test_every_shipped_scenario_loads_under_its_file_name(path: Path):
    scenario = load_scenario(path)
    assert scenario.name == path.stem
    assert scenario.source_path == str(path)
    assert scenario.description
    assert len({u.id for u in scenario.uavs}) == len(scenario.uavs)


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("paper-*.toml")), ids=lambda p: p.stem)
def test_every_paper_scenario_starts_8_m_behind_at_10_m(path: Path):
    scenario = load_scenario(path)
    expected = (
        [(-8.0, 0.0, 10.0)] if len(scenario.uavs) == 1 else [(-8.0, 4.0, 10.0), (-8.0, -4.0, 10.0)]
    )
    assert [u.offset_m for u in scenario.uavs] == expected
    assert "Fig." in scenario.description


def test_square_lands_only_on_the_sides_perpendicular_to_x():
    scenario = load_scenario(SCENARIOS / "paper-8a-square-5m.toml")
    assert scenario.rover.path == WaypointPath(
        points=((0.0, 0.0), (5.0, 0.0), (5.0, 5.0), (0.0, 5.0)), loop=True, corner_radius_m=1.0
    )
    assert scenario.landing.policy == "straight-only"
    assert scenario.landing.headings_deg == (90.0, -90.0)


def test_the_route_policy_and_its_window_bounds_are_read():
    scenario = load_scenario(SCENARIOS / "field-staircase-5mps-route.toml")
    assert scenario.landing.policy == "route"
    assert scenario.landing.min_window_s == 1.5
    assert scenario.landing.straight_max_yaw_rate_dps == 25.0


def test_absent_optional_tables_and_keys_take_the_dataclass_defaults(tmp_path: Path):
    scenario = load_scenario(write(tmp_path, MINIMAL))
    assert scenario.seed == 0
    assert scenario.max_time_s == 120.0
    assert scenario.estimator == "vision"
    assert scenario.description == ""
    assert scenario.rover.path == StraightPath()
    assert scenario.rover.speed_mps == 1.0
    assert scenario.rover.speed_profile is None
    assert scenario.uavs == (UavSpec(id=1, offset_m=(-8.0, 0.0, 10.0)),)
    assert scenario.landing == LandingPolicySpec()
    assert scenario.camera == CameraSpec()
    assert scenario.disturbance == DisturbanceSpec()
    assert scenario.vehicle == VehicleSpec()
    assert scenario.sim == SimSpec()


def test_ints_become_floats_and_arrays_become_tuples(tmp_path: Path):
    text = MINIMAL.replace("[rover]", "[rover]\nspeed_profile = [[0, 1], [10, 3]]")
    scenario = load_scenario(write(tmp_path, text + "[disturbance]\nwind_mps = [1, 2]\n"))
    assert scenario.rover.speed_mps is None
    assert scenario.rover.speed_profile == ((0.0, 1.0), (10.0, 3.0))
    assert all(isinstance(v, float) for pair in scenario.rover.speed_profile for v in pair)
    assert scenario.disturbance.wind_mps == (1.0, 2.0)
    assert isinstance(scenario.uavs[0].offset_m, tuple)
    assert isinstance(scenario.uavs[0].offset_m[0], float)


def test_parse_scenario_names_the_given_source():
    with pytest.raises(ScenarioError) as caught:
        parse_scenario({"name": "x"}, "campaign variant 3")
    assert str(caught.value).startswith("campaign variant 3: key 'rover': ")
    scenario = parse_scenario(
        {
            "name": "x",
            "rover": {"path": {"kind": "straight"}},
            "uav": [{"id": 1, "offset_m": [0, 0, 5]}],
        },
        "campaign variant 3",
    )
    assert scenario.source_path == "campaign variant 3"


def test_unknown_top_level_key_is_named_with_the_allowed_keys(tmp_path: Path):
    error = refusal(tmp_path, 'colour = "red"\n' + MINIMAL)
    assert_names(error, "colour", "name", "seed", "max_time_s", "rover", "uav")


def test_unknown_key_inside_rover_path_is_named_with_that_kinds_keys(tmp_path: Path):
    text = MINIMAL.replace('{ kind = "straight" }', '{ kind = "sine", amplitude = 5 }')
    error = refusal(tmp_path, text)
    assert_names(
        error, "rover.path.amplitude", "kind", "amplitude_m", "wavelength_m", "heading_deg"
    )
    assert "unknown" in str(error)


def test_wrong_type_is_refused(tmp_path: Path):
    error = refusal(tmp_path, MINIMAL.replace("[rover]", '[rover]\nspeed_mps = "fast"'))
    assert_names(error, "rover.speed_mps", "a number in [0, 40]")
    assert '"fast"' in str(error)


def test_a_boolean_is_not_a_number(tmp_path: Path):
    error = refusal(tmp_path, "max_time_s = true\n" + MINIMAL)
    assert_names(error, "max_time_s", "a number in (0, 3600]")
    assert "true" in str(error)


def test_a_float_is_not_an_integer(tmp_path: Path):
    error = refusal(tmp_path, "seed = 1.5\n" + MINIMAL)
    assert_names(error, "seed", "an integer in [0, ")


def test_impossible_value_is_refused_with_the_accepted_range(tmp_path: Path):
    error = refusal(tmp_path, MINIMAL + "[disturbance]\nframe_dropout = 1.5\n")
    assert_names(error, "disturbance.frame_dropout", "a number in [0, 1)")
    assert "got 1.5" in str(error)


def test_negative_speed_message_reads_as_one_line(tmp_path: Path):
    path = write(tmp_path, MINIMAL.replace("[rover]", "[rover]\nspeed_mps = -1"))
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    expected = "expected a number in [0, 40], got -1"
    assert str(caught.value) == f"{path}: key 'rover.speed_mps': {expected}"


@pytest.mark.parametrize(
    ("table", "line", "key"),
    [
        ("camera", "width_px = 8", "camera.width_px"),
        ("camera", "hfov_deg = 179", "camera.hfov_deg"),
        ("camera", "tilt_deg = 91", "camera.tilt_deg"),
        ("camera", "rate_hz = 0", "camera.rate_hz"),
        ("disturbance", "pixel_noise_px = -0.1", "disturbance.pixel_noise_px"),
        ("disturbance", "gust_std_mps = -1", "disturbance.gust_std_mps"),
        ("vehicle", "hover_thrust = 1", "vehicle.hover_thrust"),
        ("vehicle", "mass_kg = 0", "vehicle.mass_kg"),
        ("vehicle", "max_tilt_deg = 90", "vehicle.max_tilt_deg"),
        ("vehicle", "attitude_tau_s = 0", "vehicle.attitude_tau_s"),
        ("sim", "physics_dt_s = 0.1", "sim.physics_dt_s"),
        ("sim", "control_rate_hz = 0", "sim.control_rate_hz"),
        ("sim", "control_rate_hz = 1000", "sim.control_rate_hz"),
        ("landing", "heading_tolerance_deg = 0", "landing.heading_tolerance_deg"),
        ("landing", 'policy = "sometimes"', "landing.policy"),
        ("landing", "min_window_s = -1", "landing.min_window_s"),
        ("landing", "straight_max_lateral_mps2 = 0", "landing.straight_max_lateral_mps2"),
        ("landing", "straight_max_yaw_rate_dps = 0", "landing.straight_max_yaw_rate_dps"),
    ],
)
def test_each_impossible_setting_names_its_key(tmp_path: Path, table: str, line: str, key: str):
    error = refusal(tmp_path, f"{MINIMAL}[{table}]\n{line}\n")
    assert error.key == key


@pytest.mark.parametrize(
    ("path", "key"),
    [
        ('{ kind = "waypoints", points = [[0, 0]] }', "rover.path.points"),
        ('{ kind = "waypoints", points = [[0, 0], [5, 0], [5, 0]] }', "rover.path.points[2]"),
        (
            '{ kind = "waypoints", points = [[0, 0], [5, 0]], corner_radius_m = -1 }',
            "rover.path.corner_radius_m",
        ),
        (
            '{ kind = "waypoints", points = [[0, 0], [2, 0], [2, 2]], corner_radius_m = 3 }',
            "rover.path.corner_radius_m",
        ),
        (
            '{ kind = "waypoints", points = [[0, 0], [5, 0], [5, 5], [0, 0]], loop = true }',
            "rover.path.points[3]",
        ),
        ('{ kind = "waypoints", points = [[0, 0], [9, 0], [3, 0]] }', "rover.path.points[1]"),
        ('{ kind = "sine", amplitude_m = 5, wavelength_m = 0 }', "rover.path.wavelength_m"),
        ('{ kind = "sine", amplitude_m = -1 }', "rover.path.amplitude_m"),
        ('{ kind = "sine" }', "rover.path.amplitude_m"),
        ('{ kind = "staircase", step_length_m = 0, step_width_m = 3 }', "rover.path.step_length_m"),
        ('{ kind = "staircase", step_length_m = 5, step_width_m = 0 }', "rover.path.step_width_m"),
        (
            '{ kind = "staircase", step_length_m = 5, step_width_m = 1 }',
            "rover.path.corner_radius_m",
        ),
        ('{ kind = "circle" }', "rover.path.kind"),
        ("{ heading_deg = 0 }", "rover.path.kind"),
    ],
)
def test_impossible_paths_name_the_path_key(tmp_path: Path, path: str, key: str):
    error = refusal(tmp_path, MINIMAL.replace('{ kind = "straight" }', path))
    assert error.key == key


def test_speed_mps_and_speed_profile_together_are_refused(tmp_path: Path):
    text = MINIMAL.replace("[rover]", "[rover]\nspeed_mps = 1\nspeed_profile = [[0, 1]]")
    error = refusal(tmp_path, text)
    assert_names(error, "rover.speed_profile", "speed_mps", "not both")


def test_speed_profile_times_must_strictly_increase(tmp_path: Path):
    text = MINIMAL.replace("[rover]", "[rover]\nspeed_profile = [[0, 1], [5, 2], [5, 3]]")
    error = refusal(tmp_path, text)
    assert_names(error, "rover.speed_profile[2]", "t_s > 5", "strictly increase")


def test_speed_profile_speeds_must_not_be_negative(tmp_path: Path):
    text = MINIMAL.replace("[rover]", "[rover]\nspeed_profile = [[0, 1], [5, -2]]")
    assert_names(refusal(tmp_path, text), "rover.speed_profile[1]", "v_mps in [0, 40]")


def test_duplicate_uav_ids_are_refused(tmp_path: Path):
    error = refusal(tmp_path, MINIMAL + "[[uav]]\nid = 1\noffset_m = [-8, 4, 10]\n")
    assert_names(error, "uav[1].id", "an id no other UAV has")


def test_a_uav_offset_needs_three_numbers(tmp_path: Path):
    error = refusal(tmp_path, MINIMAL.replace("[-8, 0, 10]", "[-8, 0]"))
    assert_names(error, "uav[0].offset_m", "an array of 3 numbers")


def test_a_scenario_without_uavs_is_refused(tmp_path: Path):
    error = refusal(tmp_path, MINIMAL.split("[[uav]]")[0])
    assert_names(error, "uav", "[[uav]]")


def test_missing_name_is_refused(tmp_path: Path):
    error = refusal(tmp_path, MINIMAL.replace('name = "minimal"\n', ""))
    assert_names(error, "name", "a non-empty string")
    assert "required" in str(error)


def test_invalid_toml_is_refused_with_the_parser_position(tmp_path: Path):
    error = refusal(tmp_path, "name = \n")
    assert error.key == FILE_KEY
    assert error.expected == "valid TOML"
    assert "line 1" in str(error)


def test_a_missing_file_is_refused(tmp_path: Path):
    path = tmp_path / "nowhere.toml"
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    assert caught.value.key == FILE_KEY
    assert str(caught.value) == f"{path}: expected an existing scenario file, got no such file"


def test_scenario_error_is_a_value_error_that_survives_pickling(tmp_path: Path):
    error = refusal(tmp_path, "seed = -1\n" + MINIMAL)
    assert isinstance(error, ValueError)
    copy = pickle.loads(pickle.dumps(error))
    assert (copy.path, copy.key, copy.expected, str(copy)) == (
        error.path,
        error.key,
        error.expected,
        str(error),
    )
