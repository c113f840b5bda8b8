"""The operator at the field, as the emulator plays them in fast mode and in hil.

A real pilot flies the UAV to its station in Position mode and, once the
companion streams its setpoint (PX4 refuses the switch otherwise), flips
the RC mode switch to Offboard: that is the engage (PX4's convention). When
the scenario says so (``pilot_takeover_at_s``), the pilot takes the vehicle
back with the same switch, to Position with the sticks centred, which holds.
After a companion restart the operator engages the new service again; after
a takeover, never.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from emulator.px4 import modes
from emulator.px4.modes import Px4Mode


@dataclass
class Pilot:
    takeover_at_s: float | None = None
    wants_engage: bool = True
    took_over: bool = False
    engages: int = 0

    def act(self, t_s: float, rc_switch: Callable[[Px4Mode], bool]) -> str | None:
        """One look at the vehicle; ``rc_switch`` is the RC mode switch. Returns what was done."""
        if self.takeover_at_s is not None and not self.took_over and t_s >= self.takeover_at_s:
            self.took_over, self.wants_engage = True, False
            rc_switch(modes.POSCTL)
            return f"the pilot takes over at t={t_s:.2f} s"
        if self.wants_engage and rc_switch(modes.OFFBOARD):
            self.wants_engage = False
            self.engages += 1
            return f"the pilot switches to Offboard at t={t_s:.2f} s"
        return None
