"""PX4's land detector reduced to what a point mass can tell: contact, thrust, time.

PX4's multicopter land detector (``land_detector/MulticopterLandDetector``)
declares "landed" in three stages, each a third of ``LNDMC_TRIG_TIME``
after the one before (ground contact → maybe landed → landed; the SITL log
in shared/data shows 0.35 s and 0.34 s between them with the 1 s default),
and keeps "landed" after arming until the thrust says take-off. Here the
contact itself is exact (the surface is known), so the stages are timed
from it: in contact with the thrust below hover (or disarmed) for a third of
the trigger time → ground contact, two thirds → maybe landed, all of it →
landed.
"""

from __future__ import annotations

import enum


class LandedState(enum.IntEnum):
    """EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE), which MAVSDK turns into landed_state."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class LandDetector:
    """``update`` once per physics step; ``landed`` and ``landed_for_s`` are its outputs."""

    __slots__ = ("contact_for_s", "ground_contact", "landed", "landed_for_s", "maybe_landed")

    def __init__(self, landed: bool) -> None:
        self.landed = self.maybe_landed = self.ground_contact = landed
        self.contact_for_s = 0.0
        self.landed_for_s = 0.0

    def update(
        self,
        dt: float,
        in_contact: bool,
        armed: bool,
        thrust_sp: float,
        hover_thrust: float,
        trigger_time_s: float,
    ) -> bool:
        """Advance by ``dt``; returns True on the step "landed" became true (a touchdown)."""
        self.contact_for_s = self.contact_for_s + dt if in_contact else 0.0
        was_landed = self.landed
        resting = in_contact and (not armed or thrust_sp < hover_thrust)
        held = self.contact_for_s
        # Arming on the ground must not flip "landed": only a fresh touchdown waits it out.
        self.landed = resting and (not armed or was_landed or held >= trigger_time_s)
        self.maybe_landed = self.landed or (resting and held >= trigger_time_s * 2.0 / 3.0)
        self.ground_contact = self.maybe_landed or (resting and held >= trigger_time_s / 3.0)
        self.landed_for_s = self.landed_for_s + dt if self.landed else 0.0
        return self.landed and not was_landed
