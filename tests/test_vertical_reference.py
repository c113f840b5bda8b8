"""The height reference sinks at the profile's rate, but never runs far ahead of the UAV.

A UAV held up over the pad (ground effect, a gust from below) with a reference
that sank on at the touchdown speed built a z error that, once the UAV was free,
met the pad at 0.5 m/s and more (field profile, Fig. 9b and 10b).
"""

from __future__ import annotations

import math

import pytest

from companion.control.vertical_reference import DescentLimits, VerticalReference

DT = 0.02


def test_a_followed_descent_sinks_at_the_profiles_rate():
    limits = DescentLimits()
    ref = VerticalReference(limits)
    ref.update(0.0, -math.inf, 2.0)
    height = 2.0
    for k in range(1, 50):
        h, rate = ref.update(k * DT, -math.inf, height)
        height = h  # the UAV follows exactly
    expected = limits.touchdown_speed_mps + limits.speed_per_height_per_s * height
    assert -rate == pytest.approx(expected, rel=0.05)


def test_a_uav_held_up_keeps_the_reference_within_its_lead():
    limits = DescentLimits()
    ref = VerticalReference(limits)
    ref.update(0.0, -math.inf, 0.05)
    for k in range(1, 200):  # 4 s floating 5 cm over the pad
        h, rate = ref.update(k * DT, -math.inf, 0.05)
        assert h >= 0.05 - limits.max_lead_m - 1e-9
        assert rate <= 0.0  # held, never lifted
    assert h == pytest.approx(0.05 - limits.max_lead_m)


def test_the_lead_bound_never_lifts_a_reference_the_uav_dropped_below():
    limits = DescentLimits()
    ref = VerticalReference(limits)
    ref.update(0.0, -math.inf, 1.0)
    ref.update(DT, -math.inf, 1.0)
    h0 = ref.height_m
    h, rate = ref.update(2 * DT, -math.inf, 3.0)  # the estimate jumped up 2 m
    assert h <= h0 and rate <= 0.0
