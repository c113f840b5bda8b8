"""Eq. 12–14 (typo fixed) with the FLU sign convention and the clamps."""

import math

import pytest

from companion.control.attitude_mapping import GRAVITY_MPS2, AttitudeLimits, attitude_from_input

LIMITS = AttitudeLimits(max_tilt_deg=35.0, hover_thrust=0.42)


def test_zero_input_and_still_rover_is_level_hover_at_hover_thrust():
    cmd = attitude_from_input((0, 0, 0, 0), (0, 0, 0), 0.0, 0.3, LIMITS)
    assert cmd.roll_rad == 0.0 and cmd.pitch_rad == 0.0
    assert cmd.thrust == pytest.approx(0.42)
    assert cmd.yaw_rad == pytest.approx(0.3)


def test_small_inputs_follow_the_papers_equations():
    u1, u2 = -0.1, 0.05
    a_rx, a_ry = 0.03, -0.02
    cmd = attitude_from_input((u1, u2, 0, 0), (a_rx, a_ry, 0), 0.0, 0.0, LIMITS)
    assert cmd.pitch_rad == pytest.approx((a_rx - u1) / GRAVITY_MPS2, rel=1e-3)
    assert cmd.roll_rad == pytest.approx((u2 - a_ry) / GRAVITY_MPS2, rel=1e-3)
    # T = m(a_rz − u3) + m g, normalised by m g and scaled by the hover thrust.
    u3, a_rz = -0.2, 0.05
    level = attitude_from_input((0, 0, u3, 0), (0, 0, a_rz), 0.0, 0.0, LIMITS)
    assert level.thrust == pytest.approx((a_rz - u3 + GRAVITY_MPS2) / GRAVITY_MPS2 * 0.42)


def test_target_ahead_pitches_nose_down_and_target_left_rolls_left_side_down():
    ahead = attitude_from_input((-1.0, 0, 0, 0), (0, 0, 0), 0.0, 0.0, LIMITS)
    assert ahead.pitch_rad > 0  # FLU: positive pitch accelerates forward
    left = attitude_from_input((0, -1.0, 0, 0), (0, 0, 0), 0.0, 0.0, LIMITS)
    assert left.roll_rad < 0  # FLU: negative roll accelerates to the left


def test_tilt_and_thrust_are_clamped():
    cmd = attitude_from_input((-100.0, 100.0, -100.0, 0), (0, 0, 0), 0.0, 0.0, LIMITS)
    assert abs(cmd.pitch_rad) <= math.radians(35.0) + 1e-12
    assert abs(cmd.roll_rad) <= math.radians(35.0) + 1e-12
    assert cmd.thrust <= LIMITS.max_thrust
    low = attitude_from_input((0, 0, 100.0, 0), (0, 0, 0), 0.0, 0.0, LIMITS)
    assert low.thrust >= LIMITS.min_thrust


def test_yaw_rate_is_rover_rate_minus_u4_and_clamped():
    cmd = attitude_from_input((0, 0, 0, -0.2), (0, 0, 0), 0.1, 1.0, LIMITS)
    assert cmd.yaw_rate_radps == pytest.approx(0.3)
    assert cmd.yaw_rad == pytest.approx(1.0 + 0.3 * LIMITS.yaw_lead_s)
    fast = attitude_from_input((0, 0, 0, -50.0), (0, 0, 0), 0.0, 0.0, LIMITS)
    assert fast.yaw_rate_radps == pytest.approx(math.radians(LIMITS.max_yaw_rate_dps))
