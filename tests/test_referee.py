"""The referee sees danger: uncleared landings, the rover's solid body, collisions, crashes."""

import numpy as np

from companion.messages import RoverState
from emulator.referee import CompanionEnd, Referee
from emulator.touchdown import Contact, ContactKind, detect_contact

ROVER = RoverState(10.0, (0.0, 0.0, 0.4), (2.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
BODY = (1.6, 1.2)


def touch(x, y, z=0.39, vz=-0.4, previous_z=0.45):
    return detect_contact(
        10.0, np.array([x, y, z]), np.array([2.0, 0.0, vz]), ROVER, 1.0, 1.0, previous_z, BODY
    )


CLEARED_1 = {"autopilot_mode": "OFFBOARD", "cleared_uav_id": 1, "leaving": False}


def referee():
    return Referee([1, 2], BODY)


def test_a_soft_touchdown_on_the_pad_is_a_landing_only_when_cleared():
    ref = referee()
    ref.contact(
        1, touch(0.1, 0.0), ROVER, autopilot_mode="OFFBOARD", cleared_uav_id=1, leaving=False
    )
    ref.contact(
        2, touch(-0.1, 0.1), ROVER, autopilot_mode="OFFBOARD", cleared_uav_id=1, leaving=False
    )
    results = {r.id: r for r in ref.finish({}, 60.0)}
    assert results[1].outcome == "landed" and results[1].landed
    assert results[2].outcome == "uncleared_landing" and results[2].unsafe
    assert "UAV 1 was cleared" in results[2].reason


def test_the_rover_body_is_solid_outside_the_pad():
    contact = touch(0.7, 0.0)  # ahead of the 1 m pad, on the 1.6 m body
    assert contact is not None and contact.kind is ContactKind.HIT_ROVER
    # And from the side: the rover drives into a UAV flying below the pad's height.
    side = touch(0.75, 0.55, z=0.3, vz=0.0, previous_z=0.3)
    assert side is not None and side.kind is ContactKind.HIT_ROVER
    ref = referee()
    ref.contact(1, contact, ROVER, **CLEARED_1)
    assert ref.results[1].outcome == "hit_rover" and 1 in ref.down


def test_the_ground_far_from_the_rover_under_px4_land_is_the_end_of_an_abort():
    far = Contact(ContactKind.OFF_PAD, 30.0, (-2.0, 15.0), 0.6)
    ref = referee()
    ref.contact(1, far, ROVER, autopilot_mode="LAND", cleared_uav_id=None, leaving=False)
    end = CompanionEnd(True, "released", "landing aborted: target lost for 10 s")
    results = ref.finish({1: end, 2: CompanionEnd(False, "idle")}, 60.0)
    assert results[0].outcome == "aborted" and not results[0].unsafe
    assert results[1].outcome == "grounded"


def test_the_ground_in_offboard_or_next_to_the_rover_is_off_pad():
    ref = referee()
    ref.contact(
        1,
        Contact(ContactKind.OFF_PAD, 5.0, (-9.0, 0.0), 0.5),
        ROVER,
        autopilot_mode="OFFBOARD",
        cleared_uav_id=1,
        leaving=False,
    )
    ref.contact(
        2,
        Contact(ContactKind.OFF_PAD, 5.0, (1.5, 0.0), 0.5),
        ROVER,
        autopilot_mode="LAND",
        cleared_uav_id=1,
        leaving=False,
    )
    assert ref.results[1].outcome == ref.results[2].outcome == "off_pad"


def test_two_uavs_closer_than_a_metre_collide_and_the_minimum_is_kept():
    ref = referee()
    ref.separation(1.0, {1: np.array([0.0, 0.0, 10.0]), 2: np.array([6.0, 0.0, 10.0])})
    assert ref.min_separation_m == 6.0
    ref.separation(2.0, {1: np.array([0.0, 0.0, 10.0]), 2: np.array([0.0, 0.9, 10.0])})
    assert ref.min_separation_m == 0.9
    results = ref.finish({}, 60.0)
    assert [r.outcome for r in results] == ["collision", "collision"]
    assert all(r.unsafe for r in results)


def test_a_contact_after_leaving_the_pad_is_a_crash():
    ref = referee()
    ref.contact(
        1, touch(0.0, 0.0), ROVER, autopilot_mode="OFFBOARD", cleared_uav_id=1, leaving=False
    )
    ground = Contact(ContactKind.OFF_PAD, 20.0, (-20.0, 5.0), 3.0)
    ref.contact(1, ground, ROVER, autopilot_mode="OFFBOARD", cleared_uav_id=2, leaving=True)
    assert ref.results[1].outcome == "collision"
    assert ref.results[1].touchdown_error_m is not None  # the landing is still on record


def test_unscored_uavs_end_as_their_companion_did():
    ref = Referee([1, 2, 3], BODY)
    ends = {
        1: CompanionEnd(True, "handed_over", "PX4 switched to POSCTL"),
        2: CompanionEnd(True, "engaged"),
        3: CompanionEnd(False, "idle", "PX4 refused Offboard"),
    }
    outcomes = [r.outcome for r in ref.finish(ends, 60.0)]
    assert outcomes == ["handed_over", "timeout", "grounded"]


def test_time_from_the_rovers_clearance_to_touchdown_is_kept_per_uav():
    ref = referee()
    ref.flag(0.0, 1)
    ref.contact(1, touch(0.0, 0.0), ROVER, **CLEARED_1)
    ref.flag(3.0, None)
    ref.flag(12.0, 2)
    at_20 = Contact(ContactKind.LANDED, 20.0, (0.1, 0.0), 0.4)
    ref.contact(2, at_20, ROVER, autopilot_mode="OFFBOARD", cleared_uav_id=2, leaving=False)
    first, second = ref.finish({}, 60.0)
    assert first.cleared_to_touchdown_s == 10.0  # touch() lands at t = 10
    assert second.cleared_to_touchdown_s == 8.0


def test_a_uav_that_slides_over_the_pads_edge_after_touching_down_is_off_pad():
    ref = referee()
    ref.contact(1, touch(0.3, 0.0), ROVER, **CLEARED_1)
    assert ref.resting(1, np.array([0.45, 0.1, 0.4]), ROVER, 1.0)  # still on it
    assert not ref.resting(1, np.array([-0.55, 0.0, 0.4]), ROVER, 1.0)  # over the back edge
    (first, _) = ref.finish({2: CompanionEnd(False, "idle")}, 60.0)
    assert first.outcome == "off_pad" and first.unsafe and "slid off" in first.reason
    assert 1 in ref.down
