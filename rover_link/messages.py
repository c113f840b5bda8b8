"""Messages the rover publishes and hears, defined once.

The rover is the master of the landing schedule (paper §VI): it tells the UAVs
where it is, whether landing is safe now and who may land. Every message is a
small frozen dataclass stamped with the time it describes, in seconds on the
clock of whoever produced it (the simulated clock in the emulator). Positions
are in the world frame (x, y horizontal, z up), SI units.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class RoverState:
    """Where the landing pad is and how it moves.

    ``position_m`` is the centre of the pad's top surface; heading is the
    direction of travel, counter-clockwise from world x.
    """

    t_s: float
    position_m: Vec3
    velocity_mps: Vec3
    acceleration_mps2: Vec3
    heading_rad: float
    yaw_rate_radps: float


@dataclass(frozen=True, slots=True)
class LandingWindow:
    """How much straight road the rover has ahead, from its route (issue 15.4).

    Seconds at the rover's current speed, counted from the flag's time: a UAV
    that knows them starts its last metres of descent only where they fit, and
    waits out a corner close to the pad instead of descending into it.
    ``straight_left_s`` is 0 in a corner; ``next_straight_in_s`` is how long until
    the straight stretch after the coming corner begins, ``next_straight_s`` how
    long that one lasts. Each is capped at the rover's look-ahead horizon (a
    stretch that reaches it is "at least this long").
    """

    straight_left_s: float
    next_straight_in_s: float
    next_straight_s: float


@dataclass(frozen=True, slots=True)
class LandingFlag:
    """The rover's word on landing: is it safe now, and which UAV may land.

    ``cleared_uav_id`` is ``None`` when nobody is cleared; ``queue`` is the
    landing order still to come, the cleared UAV first.
    """

    t_s: float
    safe: bool
    cleared_uav_id: int | None
    queue: tuple[int, ...] = ()
    seq: int = 0
    engaged_uav_ids: tuple[int, ...] = ()
    """UAVs the rover's operator has engaged (fleet engage); a companion acts on its id
    appearing here, never on finding it already present when it starts."""
    window: LandingWindow | None = None
    """The straight road ahead, where the rover knows its route (policy "route");
    ``None`` = unknown: an older rover, or no route, and the UAVs land as they always did."""


class UavPhase(enum.Enum):
    """What a UAV reports it is doing, as the rover needs to know it."""

    WAITING = "waiting"
    APPROACHING = "approaching"
    LANDING = "landing"
    LANDED = "landed"
    TAKING_OFF = "taking_off"
    ABORTED = "aborted"
    DONE = "done"
    IDLE = "idle"  # the companion runs but is not engaged: it commands nothing
    HANDED_OVER = "handed_over"  # the pilot took the vehicle: out of the schedule for good


@dataclass(frozen=True, slots=True)
class UavStatus:
    """A UAV's status report back to the rover."""

    t_s: float
    uav_id: int
    phase: UavPhase
    seq: int = 0
