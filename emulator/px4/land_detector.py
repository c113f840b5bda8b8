"""PX4's land detector reduced to what a point mass can tell: contact, thrust, time.

PX4's multicopter land detector (``land_detector/MulticopterLandDetector``)
declares "landed" once the vehicle has had ground contact with low thrust
and no vertical motion for its trigger time, and keeps "landed" after arming
until the thrust says take-off. Here ground contact is exact (the surface
is known), so "landed" is: in contact, and either disarmed, or the thrust
below hover and (already landed, or in contact for ``LNDMC_TRIG_TIME``).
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

    __slots__ = ("contact_for_s", "landed", "landed_for_s")

    def __init__(self, landed: bool) -> None:
        self.landed = landed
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
        # Arming on the ground must not flip "landed": only a fresh touchdown waits it out.
        self.landed = in_contact and (
            not armed
            or (thrust_sp < hover_thrust and (was_landed or self.contact_for_s >= trigger_time_s))
        )
        self.landed_for_s = self.landed_for_s + dt if self.landed else 0.0
        return self.landed and not was_landed
