"""Contact with the pad or the ground, scored in the pad's frame (SPEC §5.3).

A touchdown counts as a landing when the UAV's centre comes down through the
pad's top surface inside the pad (pad frame: x forward, y left) with a speed
relative to the pad of at most the vehicle's limit. Coming down through the
pad too fast is a hard landing; reaching pad height outside the pad's
outline but inside the rover's body (a solid box under the pad, larger than
it) is hitting the rover — from above or from the side, as when the rover
drives into a UAV flying low; reaching the ground is landing off the pad.
Whether a contact is a failure depends on who flew it there: the referee
(``emulator.referee``) decides.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from companion.messages import RoverState

if TYPE_CHECKING:
    from emulator.scenario import Scenario


class _ContactRecord(Protocol):
    @property
    def velocity_mps(self) -> tuple[float, float, float]: ...


class ContactKind(enum.Enum):
    LANDED = "landed"
    HARD_LANDING = "hard_landing"
    HIT_ROVER = "hit_rover"
    OFF_PAD = "off_pad"


@dataclass(frozen=True)
class Contact:
    kind: ContactKind
    t_s: float
    offset_m: tuple[float, float]
    rel_speed_mps: float

    @property
    def error_m(self) -> float:
        return math.hypot(*self.offset_m)


def pad_frame_offset(position_m: np.ndarray, rover: RoverState) -> tuple[float, float]:
    """The UAV's horizontal offset from the pad centre, in the pad's frame."""
    dx = float(position_m[0]) - rover.position_m[0]
    dy = float(position_m[1]) - rover.position_m[1]
    c, s = math.cos(rover.heading_rad), math.sin(rover.heading_rad)
    return c * dx + s * dy, -s * dx + c * dy


def detect_contact(
    t_s: float,
    position_m: np.ndarray,
    velocity_mps: np.ndarray,
    rover: RoverState,
    pad_size_m: float,
    max_speed_mps: float,
    previous_z_m: float,
    body_size_m: tuple[float, float] | None = None,
) -> Contact | None:
    """The contact this physics step ends in, if any (the UAV was airborne before it)."""
    z = float(position_m[2])
    if z > rover.position_m[2] and z > 0.0:
        return None  # above the pad's surface and the ground: nothing to touch (the usual case)
    offset = pad_frame_offset(position_m, rover)
    rel_speed = float(np.linalg.norm(np.subtract(velocity_mps, rover.velocity_mps)))
    half_pad = pad_size_m / 2.0
    length, width = body_size_m or (pad_size_m, pad_size_m)
    pad_z = rover.position_m[2]
    on_pad = abs(offset[0]) <= half_pad and abs(offset[1]) <= half_pad
    over_rover = abs(offset[0]) <= length / 2.0 and abs(offset[1]) <= width / 2.0
    if z <= pad_z < previous_z_m and on_pad:
        kind = ContactKind.LANDED if rel_speed <= max_speed_mps else ContactKind.HARD_LANDING
        return Contact(kind, t_s, offset, rel_speed)
    if z <= pad_z and over_rover:
        return Contact(ContactKind.HIT_ROVER, t_s, offset, rel_speed)
    if z <= 0.0:
        return Contact(ContactKind.OFF_PAD, t_s, offset, rel_speed)
    return None


def step_contact(
    t_s: float,
    position_m: np.ndarray,
    velocity_mps: np.ndarray,
    records: Sequence[_ContactRecord],
    seen: int,
    rover: RoverState,
    scenario: Scenario,
    previous_z_m: float,
) -> tuple[Contact | None, int]:
    """``detect_contact`` for one step of a vehicle, and how many contact records are seen.

    The vehicle clamps its velocity to the surface on contact and records the one it had
    before (``records``, newest last): a contact this step is scored on that one, not on
    the clamped velocity — the same for the fast runner's autopilot and hil's vehicle.
    """
    fresh = len(records) > seen
    velocity = np.array(records[-1].velocity_mps) if fresh else velocity_mps
    contact = detect_contact(
        t_s,
        position_m,
        velocity,
        rover,
        scenario.rover.pad_size_m,
        scenario.vehicle.max_touchdown_speed_mps,
        previous_z_m,
        scenario.rover.body_size_m,
    )
    return contact, len(records)
