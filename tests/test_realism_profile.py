"""The [realism] table: ideal by default, field at SPEC §5.6's floors, each key on its own."""

from __future__ import annotations

import tomllib
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from emulator.realism import FIELD, IDEAL, RealismSpec
from emulator.realism.seeding import model_rng
from emulator.scenario_loader import ScenarioError, load_scenario, parse_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def _scenario(realism: dict | None):
    data = tomllib.loads((SCENARIOS / "paper-6a-straight-1mps.toml").read_text())
    if realism is not None:
        data["realism"] = realism
    return parse_scenario(data, "s.toml")


def test_every_shipped_scenario_is_ideal_unless_it_says_otherwise():
    for path in sorted(SCENARIOS.glob("*.toml")):
        scenario = load_scenario(path)
        if "realism" not in tomllib.loads(path.read_text()):
            assert scenario.realism == IDEAL
    assert IDEAL.is_ideal and not FIELD.is_ideal


def test_field_profile_has_the_spec_table_floors():
    spec = _scenario({"profile": "field"}).realism
    assert spec == FIELD
    # SPEC §5.6, row by row.
    assert (spec.position_white_m, spec.position_bias_m, spec.position_bias_tau_s) == (
        0.1,
        0.8,
        120.0,
    )
    assert (spec.velocity_white_mps, spec.velocity_bias_mps, spec.velocity_bias_tau_s) == (
        0.05,
        0.05,
        30.0,
    )
    assert (spec.height_white_m, spec.height_drift_m, spec.height_drift_tau_s) == (0.1, 0.5, 120.0)
    assert (spec.attitude_error_deg, spec.heading_error_deg) == (0.3, 2.0)
    assert (spec.camera_latency_s, spec.camera_latency_jitter_s, spec.exposure_time_s) == (
        0.06,
        0.01,
        0.008,
    )
    assert (spec.lens_k1, spec.lens_k2) == (-0.2, 0.05)
    assert (spec.calibration_focal_error, spec.calibration_principal_point_px) == (0.02, 4.0)
    assert (spec.clutter_objects, spec.clutter_range_m) == (3, 30.0)
    assert (spec.rover_position_white_m, spec.rover_position_bias_m) == (0.5, 1.0)
    assert spec.rover_velocity_white_mps == 0.1
    assert (spec.rover_origin_offset_m, spec.rover_origin_rotation_deg) == (20.0, 5.0)
    assert (spec.link_loss, spec.link_latency_s) == (0.05, 0.04)
    assert spec.attitude_delay_s == 0.02
    assert (spec.hover_thrust_drift, spec.hover_thrust_drift_period_s) == (0.1, 600.0)
    assert spec.rotor_radius_m == 0.12


def test_a_single_magnitude_is_overridden_by_its_own_key():
    field = _scenario({"profile": "field", "camera_latency_s": 0.1}).realism
    assert field.camera_latency_s == 0.1
    assert field.lens_k1 == FIELD.lens_k1
    one = _scenario({"camera_latency_s": 0.05}).realism  # ideal plus one imperfection
    assert one.profile == "ideal" and one.camera_latency_s == 0.05 and not one.is_ideal
    assert one.height_drift_m == 0.0


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("camera_latency_s", 0.03),
        ("height_drift_m", 0.1),
        ("clutter_objects", 1),
        ("lens_k1", -0.1),
        ("link_loss", 0.0),
        ("photo_ground", False),
        ("hover_thrust_drift_period_s", 1200.0),
        ("clutter_range_m", 60.0),
    ],
)
def test_the_field_profile_refuses_a_magnitude_below_its_floor(key, value):
    with pytest.raises(ScenarioError) as caught:
        _scenario({"profile": "field", key: value})
    assert caught.value.key == f"realism.{key}"
    assert "SPEC §5.6" in str(caught.value)


def test_the_field_profile_accepts_larger_magnitudes():
    spec = _scenario(
        {"profile": "field", "lens_k1": -0.3, "clutter_objects": 6, "link_loss": 0.2}
    ).realism
    assert (spec.lens_k1, spec.clutter_objects, spec.link_loss) == (-0.3, 6, 0.2)


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ({"profile": "lab"}, "realism.profile"),
        ({"latency": 0.1}, "realism.latency"),
        ({"link_loss": 1.5}, "realism.link_loss"),
        ({"camera_latency_s": -0.1}, "realism.camera_latency_s"),
        ({"clutter_objects": 2.5}, "realism.clutter_objects"),
        ({"photo_ground": 1}, "realism.photo_ground"),
    ],
)
def test_bad_realism_values_are_refused_naming_the_key(table, key):
    with pytest.raises(ScenarioError) as caught:
        _scenario(table)
    assert caught.value.key == key


def test_every_magnitude_has_a_key_and_ideal_is_all_zero_imperfection():
    names = {f.name for f in fields(RealismSpec)}
    assert set(IDEAL.magnitudes()) == names - {"profile"}
    for name, value in IDEAL.magnitudes().items():
        if isinstance(value, bool):
            assert value is False, name
        elif not name.endswith(("_tau_s", "_period_s")) and name not in (
            "sun_elevation_deg",
            "clutter_range_m",
        ):
            assert value == 0, name


def test_each_model_has_its_own_stream_whatever_else_is_drawn():
    a = model_rng(7, "camera-latency", 1).standard_normal(5)
    other = model_rng(7, "autopilot-estimate", 1)
    other.standard_normal(100)  # another model drawing first changes nothing
    b = model_rng(7, "camera-latency", 1).standard_normal(5)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, model_rng(7, "camera-latency", 2).standard_normal(5))
    assert not np.array_equal(a, model_rng(8, "camera-latency", 1).standard_normal(5))
