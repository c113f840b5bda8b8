"""The supervisor engages only on an explicit engage, lets go for good, and fails safe."""

from dataclasses import replace

from companion.messages import FlightMode, LandingFlag, TargetEstimate, UavPhase, VehicleTelemetry
from companion.safety.fault_table import Condition
from companion.safety.geofence import GeofenceConfig
from companion.safety.supervisor import (
    Command,
    EngageConfig,
    Engagement,
    FlightSupervisor,
    MissionView,
    Send,
    SupervisorConfig,
)
from companion.safety.watchdog import Ages

FRESH = Ages(setpoint_s=0.01, telemetry_s=0.01)
PAD_BELOW = TargetEstimate(0.0, "truth", (0.0, 0.0, -5.0), (0.0, 0.0, 0.0), (0, 0, 0), 0.0, 0.0)


def telem(mode="POSCTL", *, z=10.0, armed=True, landed=False, xy=(0.0, 0.0)):
    return VehicleTelemetry(0.0, (xy[0], xy[1], z), (0, 0, 0), 0, 0, 0, armed, landed, mode)


def flag(*engaged, safe=True, cleared=None):
    return LandingFlag(0.0, safe, cleared, (), 0, tuple(engaged))


def supervisor(**kw):
    return FlightSupervisor(SupervisorConfig(uav_id=1, **kw))


def engaged_by_rc(sup, t=0.0):
    assert sup.tick(t, telem("POSCTL"), FRESH).send is Send.PRIME
    intent = sup.tick(t + 0.02, telem("OFFBOARD"), FRESH)
    assert sup.engagement is Engagement.ENGAGED, sup.reason
    return intent


def test_started_it_commands_nothing_until_the_pilot_switches_to_offboard():
    sup = supervisor()
    assert sup.tick(0.0, None, Ages(None, None)).send is Send.NOTHING
    # Airborne in the pilot's mode: only the priming stream PX4 needs for an RC switch.
    for t in range(5):
        intent = sup.tick(t * 0.02, telem("POSCTL"), FRESH)
        assert intent.send is Send.PRIME and intent.command is None
    assert sup.phase(UavPhase.APPROACHING) is UavPhase.IDLE
    intent = sup.tick(0.2, telem("OFFBOARD"), FRESH)
    assert sup.engagement is Engagement.ENGAGED and sup.engaged_by == "rc"
    assert intent.send is Send.PIPELINE and sup.engagements == 1


def test_on_the_ground_it_never_primes_arms_or_engages():
    sup = supervisor(engage=EngageConfig(rc=True, rover=True))
    ground = telem("POSCTL", z=0.0, armed=True, landed=True)
    sup.tick(0.0, ground, FRESH, flag=flag())
    for t in range(1, 50):
        intent = sup.tick(t * 0.02, ground, FRESH, flag=flag(1))
        assert intent.send is Send.NOTHING and intent.command is None
    assert sup.engagement is Engagement.IDLE
    assert any("on the ground" in e for e in sup.events)


def test_a_restart_next_to_an_offboard_vehicle_does_not_fly_it():
    sup = supervisor()
    # PX4 still in Offboard (the previous service died): nothing, so PX4's failsafe acts.
    for t in range(10):
        assert sup.tick(t * 0.02, telem("OFFBOARD"), FRESH).send is Send.NOTHING
    assert sup.engagement is Engagement.IDLE
    # PX4's failsafe holds; priming resumes; only the pilot's switch engages again.
    assert sup.tick(1.0, telem("HOLD"), FRESH).send is Send.PRIME
    sup.tick(1.02, telem("OFFBOARD"), FRESH)
    assert sup.engagement is Engagement.ENGAGED


def test_an_unknown_mode_is_never_primed_into_nor_taken_for_an_engage():
    sup = supervisor()
    assert sup.tick(0.0, telem(""), FRESH).send is Send.NOTHING
    assert sup.tick(0.02, telem("UNKNOWN"), FRESH).send is Send.NOTHING
    sup.tick(0.04, telem("OFFBOARD"), FRESH)
    assert sup.engagement is Engagement.IDLE


def test_pilot_takeover_lets_go_for_good():
    sup = supervisor(engage=EngageConfig(rc=True, rover=True))
    engaged_by_rc(sup)
    intent = sup.tick(1.0, telem("POSCTL"), FRESH, MissionView(FlightMode.LAND, PAD_BELOW))
    assert sup.engagement is Engagement.HANDED_OVER
    assert sup.reason.condition is Condition.PILOT_TAKEOVER
    assert intent.send is Send.NOTHING and intent.command is None
    assert sup.phase(UavPhase.LANDING) is UavPhase.HANDED_OVER
    # Nothing more: no priming, no RC re-engage, no mode command on shutdown.
    for t, mode in enumerate(["POSCTL", "OFFBOARD", "POSCTL", "OFFBOARD"]):
        intent = sup.tick(2.0 + t, telem(mode), FRESH, flag=flag())
        assert intent.send is Send.NOTHING and intent.command is None
    assert sup.engagement is Engagement.HANDED_OVER
    assert sup.shutdown() is None
    # Only a new, explicit engage by the rover asks for Offboard again.
    intent = sup.tick(9.0, telem("POSCTL"), FRESH, flag=flag(1))
    assert intent.command is Command.OFFBOARD and sup.engagement is Engagement.ENGAGING


def test_rover_engage_acts_on_the_id_appearing_not_on_finding_it():
    sup = supervisor(engage=EngageConfig(rc=False, rover=True))
    # Already engaged when the service starts (a restart): no engage.
    for t in range(5):
        intent = sup.tick(t * 0.1, telem("POSCTL"), FRESH, flag=flag(1))
        assert intent.command is None and intent.send is Send.NOTHING
    sup.tick(1.0, telem("POSCTL"), FRESH, flag=flag())
    intent = sup.tick(1.1, telem("POSCTL"), FRESH, flag=flag(1))
    assert intent.command is Command.OFFBOARD and intent.send is Send.PRIME
    assert sup.command_done(1.2, Command.OFFBOARD, True).send is Send.PRIME
    sup.tick(1.3, telem("POSCTL"), FRESH, flag=flag(1))
    assert sup.engagement is Engagement.ENGAGING
    sup.tick(1.4, telem("OFFBOARD"), FRESH, flag=flag(1))
    assert sup.engagement is Engagement.ENGAGED and sup.engaged_by == "rover"


def test_rover_engage_is_off_by_default():
    sup = supervisor()
    sup.tick(0.0, telem("POSCTL"), FRESH, flag=flag())
    assert sup.tick(0.1, telem("POSCTL"), FRESH, flag=flag(1)).command is None


def test_refused_offboard_stays_idle_without_retrying():
    sup = supervisor(engage=EngageConfig(rc=False, rover=True))
    sup.tick(0.0, telem("POSCTL"), FRESH, flag=flag())
    sup.tick(0.1, telem("POSCTL"), FRESH, flag=flag(1))
    sup.command_done(0.2, Command.OFFBOARD, False, "COMMAND_DENIED")
    assert sup.engagement is Engagement.IDLE
    assert sup.reason.condition is Condition.OFFBOARD_REFUSED
    for t in range(10):
        assert sup.tick(0.3 + t, telem("POSCTL"), FRESH, flag=flag(1)).command is None


def test_acknowledged_offboard_that_never_shows_is_a_refusal():
    sup = supervisor(engage=EngageConfig(rc=False, rover=True))
    sup.tick(0.0, telem("POSCTL"), FRESH, flag=flag())
    sup.tick(0.1, telem("POSCTL"), FRESH, flag=flag(1))
    sup.command_done(0.2, Command.OFFBOARD, True)
    sup.tick(3.0, telem("POSCTL"), FRESH, flag=flag(1))
    assert sup.engagement is Engagement.ENGAGING
    sup.tick(3.3, telem("POSCTL"), FRESH, flag=flag(1))
    assert sup.engagement is Engagement.IDLE
    assert sup.reason.condition is Condition.OFFBOARD_REFUSED


def test_stale_telemetry_hands_the_vehicle_to_px4_hold():
    sup = supervisor()
    engaged_by_rc(sup)
    intent = sup.tick(1.0, telem("OFFBOARD"), Ages(0.01, 0.8), MissionView(FlightMode.HOVER_TRACK))
    assert intent.command is Command.HOLD and intent.send is Send.NOTHING
    assert sup.engagement is Engagement.RELEASED
    assert sup.reason.condition is Condition.TELEMETRY_LOST
    assert sup.phase(UavPhase.APPROACHING) is UavPhase.HANDED_OVER


def test_stalled_pipeline_holds_and_climbs_then_hands_over():
    sup = supervisor()
    engaged_by_rc(sup)
    view = MissionView(FlightMode.HOVER_TRACK, PAD_BELOW)
    assert sup.tick(1.0, telem("OFFBOARD"), Ages(0.5, 0.01), view).send is Send.HOLD_CLIMB
    assert sup.tick(3.9, telem("OFFBOARD"), Ages(3.4, 0.01), view).send is Send.HOLD_CLIMB
    intent = sup.tick(4.1, telem("OFFBOARD"), Ages(3.6, 0.01), view)
    assert intent.command is Command.HOLD
    assert sup.reason.condition is Condition.PIPELINE_STALLED_LONG


def test_geofence_breach_hands_over_to_px4_hold():
    sup = supervisor(geofence=GeofenceConfig(ceiling_m=30.0))
    engaged_by_rc(sup)
    intent = sup.tick(1.0, telem("OFFBOARD", z=31.0), FRESH, MissionView(FlightMode.HOVER_TRACK))
    assert intent.command is Command.HOLD and sup.reason.condition is Condition.GEOFENCE_CEILING


def test_floor_applies_away_from_the_pad_but_not_over_it():
    sup = supervisor()
    engaged_by_rc(sup)
    low_over_pad = replace(PAD_BELOW, rel_position_m=(0.5, 0.0, -0.3))
    view = MissionView(FlightMode.LAND, low_over_pad)
    assert sup.tick(1.0, telem("OFFBOARD", z=0.7), FRESH, view).command is None
    far = replace(PAD_BELOW, rel_position_m=(9.0, 0.0, -0.3))
    intent = sup.tick(1.1, telem("OFFBOARD", z=0.7), FRESH, MissionView(FlightMode.LAND, far))
    assert intent.command is Command.HOLD and sup.reason.condition is Condition.GEOFENCE_FLOOR


def test_an_abort_ends_with_px4_land_at_the_rally_point():
    sup = supervisor()
    engaged_by_rc(sup)
    view = MissionView(
        FlightMode.ABORTED,
        rally_m=(0.0, 15.0, 10.0),
        abort_reason="no word from the rover for 15 s",
        abort_condition=Condition.ROVER_LINK_SILENT_LONG,
    )
    assert sup.tick(1.0, telem("OFFBOARD"), FRESH, view).send is Send.PIPELINE
    intent = sup.tick(5.0, telem("OFFBOARD", xy=(0.0, 14.0)), FRESH, view)
    assert intent.command is Command.LAND
    assert sup.reason.condition is Condition.ROVER_LINK_SILENT_LONG
    # A refused Land falls back to Hold.
    follow = sup.command_done(5.1, Command.LAND, False, "denied")
    assert follow.command is Command.HOLD and sup.reason.condition is Condition.LAND_FAILED


def test_an_abort_that_never_reaches_its_rally_point_lands_where_it_is():
    sup = supervisor(rally_timeout_s=30.0)
    engaged_by_rc(sup)
    view = MissionView(FlightMode.ABORTED, rally_m=(0.0, 500.0, 10.0))
    assert sup.tick(1.0, telem("OFFBOARD"), FRESH, view).command is None
    assert sup.tick(31.5, telem("OFFBOARD"), FRESH, view).command is Command.LAND


def test_on_the_pad_it_disarms_once_if_px4_does_not():
    sup = supervisor()
    engaged_by_rc(sup)
    view = MissionView(FlightMode.LANDED)
    on_pad = telem("OFFBOARD", z=0.4, landed=True)
    assert sup.tick(1.0, on_pad, FRESH, view).command is None
    assert sup.tick(6.5, on_pad, FRESH, view).command is Command.DISARM
    sup.command_done(6.6, Command.DISARM, False, "denied")
    assert sup.tick(9.0, on_pad, FRESH, view).command is None
    done = sup.tick(9.1, replace(on_pad, armed=False), FRESH, view)
    assert sup.engagement is Engagement.DONE and done.send is Send.NOTHING


def test_refused_arming_for_the_take_off_stays_on_the_pad():
    sup = supervisor(goal_m=(30.0, 30.0, 10.0))
    engaged_by_rc(sup)
    on_pad = telem("OFFBOARD", z=0.4, armed=False, landed=True)
    intent = sup.tick(1.0, on_pad, FRESH, MissionView(FlightMode.TAKEOFF))
    assert intent.command is Command.ARM
    sup.command_done(1.1, Command.ARM, False, "denied")
    assert sup.engagement is Engagement.RELEASED
    assert sup.reason.condition is Condition.ARMING_REFUSED
    assert sup.phase(UavPhase.LANDED) is UavPhase.LANDED  # it still holds the pad
    assert sup.tick(2.0, on_pad, FRESH, MissionView(FlightMode.TAKEOFF)).command is None


def test_at_the_goal_it_hands_over_to_px4_hold():
    sup = supervisor(goal_m=(30.0, 30.0, 10.0))
    engaged_by_rc(sup)
    there = telem("OFFBOARD", xy=(30.2, 29.9))
    intent = sup.tick(1.0, there, FRESH, MissionView(FlightMode.GOAL))
    assert intent.command is Command.HOLD and sup.engagement is Engagement.DONE


def test_a_failed_setpoint_hands_over_to_px4_hold():
    sup = supervisor()
    engaged_by_rc(sup)
    intent = sup.setpoint_failed("link down")
    assert intent.command is Command.HOLD and sup.reason.condition is Condition.SETPOINT_FAILED


def test_shutdown_while_flying_holds_or_disarms_and_is_silent_otherwise():
    idle = supervisor()
    idle.tick(0.0, telem("POSCTL"), FRESH)
    assert idle.shutdown() is None
    flying = supervisor()
    engaged_by_rc(flying)
    assert flying.shutdown() is Command.HOLD
    on_pad = supervisor()
    engaged_by_rc(on_pad)
    on_pad.tick(1.0, telem("OFFBOARD", z=0.4, landed=True), FRESH, MissionView(FlightMode.LANDED))
    assert on_pad.shutdown() is Command.DISARM
