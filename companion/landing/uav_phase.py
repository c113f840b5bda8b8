"""What a UAV tells the rover it is doing, from its automaton's mode (one mapping for all).

The rover's schedule (``rover_link.coordinator``) acts on these phases: LANDED
holds the pad, DONE frees it, ABORTED sends a cleared UAV to the back of the
queue. A UAV hovering at its station reports APPROACHING whether or not it is
cleared: the flag, not the report, says who may descend.

Leaving the pad is TAKING_OFF until the UAV is ``clear_distance_m`` from the
pad horizontally (by its own estimate of the pad), and DONE from then on —
the next UAV is cleared only then, so it does not descend through the
climb-out of the one leaving. A UAV that no longer sees the pad while flying
to its goal is far from it.
"""

from __future__ import annotations

import math

from companion.messages import FlightMode, TargetEstimate, UavPhase

PHASES: dict[FlightMode, UavPhase] = {
    FlightMode.HOVER_TRACK: UavPhase.APPROACHING,
    FlightMode.LAND: UavPhase.LANDING,
    FlightMode.LANDED: UavPhase.LANDED,
    FlightMode.TAKEOFF: UavPhase.TAKING_OFF,
    FlightMode.GOAL: UavPhase.DONE,
    FlightMode.ABORTED: UavPhase.ABORTED,
}
CLEAR_DISTANCE_M = 6.0


def phase_of(
    mode: FlightMode,
    estimate: TargetEstimate | None = None,
    clear_distance_m: float = CLEAR_DISTANCE_M,
) -> UavPhase:
    if mode is FlightMode.GOAL and estimate is not None and estimate.valid:
        dx, dy, _ = estimate.rel_position_m
        if math.hypot(dx, dy) < clear_distance_m:
            return UavPhase.TAKING_OFF
    return PHASES[mode]
