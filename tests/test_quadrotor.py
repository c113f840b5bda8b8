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
