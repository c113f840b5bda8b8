"""The flight battery as PX4's battery status reports it: a coulomb count and a voltage.

Enough for SYS_STATUS and BATTERY_STATUS to move with the flight (current
follows thrust); a 4-cell 5 Ah pack, 4.2 V per cell full, 3.5 V empty.
"""

from __future__ import annotations

CELLS = 4
CAPACITY_MAH = 5000.0


class Battery:
    __slots__ = ("consumed_mah", "current_a")

    def __init__(self) -> None:
        self.consumed_mah = 0.0
        self.current_a = 0.0

    def update(self, dt: float, thrust: float, armed: bool) -> None:
        self.current_a = 0.5 + (30.0 * thrust if armed else 0.0)
        self.consumed_mah += self.current_a * dt / 3.6

    @property
    def remaining(self) -> float:
        """State of charge, 0..1."""
        return max(0.0, min(1.0, 1.0 - self.consumed_mah / CAPACITY_MAH))

    @property
    def voltage_v(self) -> float:
        """Pack voltage under the present load."""
        return (3.5 + 0.7 * self.remaining - 0.004 * self.current_a) * CELLS
