"""The application watchdog replaces a stale command and hands over to PX4 hold when it must."""

from companion.safety.watchdog import Ages, ApplicationWatchdog, SafetyAction, WatchdogConfig

CFG = WatchdogConfig(
    max_setpoint_age_s=0.2, max_frame_age_s=0.5, max_telemetry_age_s=0.5, hold_timeout_s=3.0
)


def test_fresh_inputs_need_no_action():
    dog = ApplicationWatchdog(CFG)
    assert dog.assess(0.0, Ages(0.02, 0.01, 0.03, uses_camera=True)).action is SafetyAction.NONE


def test_stalled_pipeline_holds_and_climbs_then_hands_over_to_px4_hold():
    dog = ApplicationWatchdog(CFG)
    first = dog.assess(10.0, Ages(0.5, 0.01))
    assert first.action is SafetyAction.HOLD_CLIMB and "pipeline stalled" in first.reason
    assert dog.assess(12.9, Ages(3.4, 0.01)).action is SafetyAction.HOLD_CLIMB
    late = dog.assess(13.1, Ages(3.6, 0.01))
    assert late.action is SafetyAction.AUTOPILOT_HOLD
    # Recovery resets the hold timer.
    assert dog.assess(14.0, Ages(0.01, 0.01)).action is SafetyAction.NONE
    assert dog.assess(14.1, Ages(0.3, 0.01)).action is SafetyAction.HOLD_CLIMB


def test_a_stalled_camera_is_reported_but_left_to_the_automaton():
    # The pipeline still closes the loop on telemetry: no open-loop hold for a camera.
    dog = ApplicationWatchdog(CFG)
    stalled = Ages(0.02, 0.01, 2.0, uses_camera=True)
    assert dog.assess(0.0, stalled).action is SafetyAction.NONE
    assert "camera stalled" in (dog.camera_stalled(stalled) or "")
    assert dog.camera_stalled(Ages(0.02, 0.01, 2.0, uses_camera=False)) is None
    assert dog.camera_stalled(Ages(0.02, 0.01, 0.1, uses_camera=True)) is None
    assert dog.camera_stalled(Ages(0.02, 0.01, None, uses_camera=True)) is not None


def test_stale_telemetry_goes_straight_to_autopilot_hold():
    dog = ApplicationWatchdog(CFG)
    verdict = dog.assess(0.0, Ages(0.01, 0.8))
    assert verdict.action is SafetyAction.AUTOPILOT_HOLD and "telemetry" in verdict.reason
    assert dog.assess(0.0, Ages(0.01, None)).action is SafetyAction.AUTOPILOT_HOLD


def test_hold_climb_setpoint_is_level_with_more_than_hover_thrust():
    sp = ApplicationWatchdog(CFG).hold_climb_setpoint(1.0, 0.7, 0.45)
    assert sp.roll_rad == 0.0 and sp.pitch_rad == 0.0 and sp.yaw_rad == 0.7
    assert sp.thrust > 0.45
