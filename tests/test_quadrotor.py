"""The emulated airframe follows setpoints the way PX4's attitude loop would."""

import math

import numpy as np
import pytest

from companion.messages import AttitudeSetpoint
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.scenario import VehicleSpec

SPEC = VehicleSpec(hover_thrust=0.45, attitude_tau_s=0.15, max_tilt_deg=35.0)


def _quad() -> PointMassQuadrotor:
    return PointMassQuadrotor(SPEC, QuadrotorState(np.array([0.0, 0.0, 10.0]), np.zeros(3)))


def _fly(quad, setpoint, seconds, dt=0.005, wind=(0.0, 0.0, 0.0)):
    for _ in range(round(seconds / dt)):
        quad.step(setpoint, np.array(wind), dt)


def test_hover_thrust_holds_altitude():
    quad = _quad()
    quad.state.thrust = SPEC.hover_thrust
    _fly(quad, AttitudeSetpoint(0, 0, 0, 0, 0, SPEC.hover_thrust), 5.0)
    assert quad.state.position_m[2] == pytest.approx(10.0, abs=1e-9)


def test_attitude_follows_a_first_order_lag():
    quad = _quad()
    target = math.radians(10.0)
    _fly(quad, AttitudeSetpoint(0, 0, target, 0, 0, SPEC.hover_thrust), SPEC.attitude_tau_s)
    # One time constant of a first-order lag: 1 − e⁻¹ of the step.
    assert quad.state.pitch_rad / target == pytest.approx(1 - math.exp(-1), abs=0.02)


def test_tilt_is_limited_and_forward_pitch_accelerates_forward():
    quad = _quad()
    _fly(quad, AttitudeSetpoint(0, 0, math.radians(80), 0, 0, SPEC.hover_thrust), 1.0)
    assert quad.state.pitch_rad <= math.radians(35.0) + 1e-9
    assert quad.state.velocity_mps[0] > 0.5


def test_wind_pushes_the_vehicle_downwind_through_drag():
    quad = _quad()
    quad.state.thrust = SPEC.hover_thrust
    _fly(quad, AttitudeSetpoint(0, 0, 0, 0, 0, SPEC.hover_thrust), 20.0, wind=(3.0, 0.0, 0.0))
    assert quad.state.velocity_mps[0] == pytest.approx(3.0, rel=0.05)


def test_yaw_takes_the_short_way_round():
    quad = _quad()
    quad.state.yaw_rad = math.radians(170)
    _fly(quad, AttitudeSetpoint(0, 0, 0, math.radians(-170), 0, SPEC.hover_thrust), 2.0)
    assert abs(math.degrees(quad.state.yaw_rad)) == pytest.approx(170, abs=0.5)


# --- the field profile's airframe (SPEC §5.6) -------------------------------------------

from emulator.quadrotor import ground_effect_factor  # noqa: E402
from emulator.realism import FIELD  # noqa: E402


def _field_quad() -> PointMassQuadrotor:
    start = QuadrotorState(np.array([0.0, 0.0, 10.0]), np.zeros(3))
    return PointMassQuadrotor(SPEC, start, FIELD)


def test_the_attitude_loop_acts_only_after_its_delay():
    quad = _field_quad()
    setpoint = AttitudeSetpoint(0, 0, math.radians(10.0), 0, 0, SPEC.hover_thrust)
    _fly(quad, setpoint, FIELD.attitude_delay_s - 0.005)
    assert quad.state.pitch_rad == 0.0  # nothing yet: the setpoint is still in the pipe
    _fly(quad, setpoint, 0.01)
    assert quad.state.pitch_rad > 0.0
    # After the delay, the same first-order lag as without it.
    _fly(quad, setpoint, SPEC.attitude_tau_s - 0.005)
    assert quad.state.pitch_rad / math.radians(10.0) == pytest.approx(1 - math.exp(-1), abs=0.03)


def test_the_thrust_that_holds_the_weight_grows_ten_percent_in_ten_minutes():
    quad = _field_quad()
    assert quad.hover_thrust_now() == SPEC.hover_thrust
    hold = AttitudeSetpoint(0, 0, 0, 0, 0, SPEC.hover_thrust)
    _fly(quad, hold, 60.0, dt=0.05)
    assert quad.state.velocity_mps[2] < -0.1  # the old hover thrust now sinks
    quad.t_s = 600.0
    assert quad.hover_thrust_now() == pytest.approx(1.1 * SPEC.hover_thrust)


def test_ground_effect_follows_cheeseman_bennett_and_fades_above_a_rotor_diameter():
    r = FIELD.rotor_radius_m
    assert ground_effect_factor(r, 0.12) == pytest.approx(1.0 / (1.0 - (1.0 / 4.0) ** 2))
    assert ground_effect_factor(r, 0.24) < 1.02
    assert ground_effect_factor(r, 2.0) == pytest.approx(1.0, abs=1e-3)
    assert ground_effect_factor(r, 0.0) == ground_effect_factor(r, r / 2.0)  # held below r/2
    assert ground_effect_factor(0.0, 0.05) == 1.0
    quad = _field_quad()
    quad.state.thrust = SPEC.hover_thrust
    hold = AttitudeSetpoint(0, 0, 0, 0, 0, SPEC.hover_thrust)
    quad.step(hold, np.zeros(3), 0.01, height_above_surface_m=0.1)
    assert quad.state.velocity_mps[2] > 0.0  # close to the pad the same thrust lifts
