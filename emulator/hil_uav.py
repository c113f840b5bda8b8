"""One UAV in hil: its emulated PX4, its companion process, its camera, and how it is scored.

The world loop asks each ``HilUav`` three things every physics step: score
what the airframe truly did (``score``: a contact with the pad or the
ground, by the same rules as fast mode, ``emulator.touchdown`` and the
referee), let the pilot act and note when the vehicle left Offboard
(``follow``), and whether anything more can happen to its score
(``settled``: landed, grounded, or out of Offboard for ``SETTLE_S`` and not
being landed by PX4).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.messages import RoverState
from emulator.hil_camera import HilCamera
from emulator.pilot import Pilot
from emulator.px4 import modes
from emulator.px4.mavlink_link import EmulatedPx4
from emulator.realism.uav_realism import UavRealism
from emulator.referee import Referee
from emulator.scenario import Scenario, UavSpec
from emulator.touchdown import step_contact

log = logging.getLogger("emulator.hil_runner")

SETTLE_S = 3.0
"""Out of Offboard this long (and not being landed by PX4): nothing more will happen."""
GROUNDED_AFTER_S = 20.0
"""A vehicle the pilot could not engage within this long (real time) is grounded."""
LEFT_PAD_M = 0.3


@dataclass
class HilUav:
    spec: UavSpec
    vehicle: EmulatedPx4
    process: asyncio.subprocess.Process | None = None
    config_path: Path | None = None
    on_pad: bool = False
    left_pad: bool = False
    previous_z_m: float = 0.0
    stats_path: Path | None = None
    contacts_seen: int = 0
    camera: HilCamera | None = None
    realism: UavRealism | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    pilot: Pilot | None = None
    out_of_offboard_since_s: float | None = None
    ever_offboard: bool = False
    restarting: bool = False

    def score(
        self,
        t_s: float,
        rover: RoverState,
        scenario: Scenario,
        referee: Referee,
        cleared_uav_id: Callable[[], int | None],
    ) -> None:
        """Score this step's true state: resting on the pad, or a fresh contact."""
        state = self.vehicle.state
        z = float(state.position_m[2])
        previous, self.previous_z_m = self.previous_z_m, z
        if self.spec.id in referee.down:
            return
        if self.on_pad:
            if z > rover.position_m[2] + LEFT_PAD_M:
                self.on_pad, self.left_pad = False, True  # took off again for its goal
            else:
                referee.resting(self.spec.id, state.position_m, rover, scenario.rover.pad_size_m)
            return
        if z > rover.position_m[2] and z > 0.0:
            return
        contact, self.contacts_seen = step_contact(
            t_s,
            state.position_m,
            state.velocity_mps,
            self.vehicle.contacts,
            self.contacts_seen,
            rover,
            scenario,
            previous,
        )
        if contact is None:
            return
        referee.contact(
            self.spec.id,
            contact,
            rover,
            autopilot_mode=self.vehicle.mode.mavsdk_name,
            cleared_uav_id=cleared_uav_id(),
            leaving=self.left_pad,
        )
        if self.spec.id not in referee.down:
            self.on_pad = True
        result = referee.results[self.spec.id]
        log.info(
            "uav %d: %s at t=%.2f s, error %.3f m",
            self.spec.id,
            result.outcome,
            t_s,
            contact.error_m,
        )

    def follow(self, t_s: float) -> None:
        """The pilot acts; note when the vehicle left Offboard (the companion let go)."""
        vehicle = self.vehicle
        if self.pilot is not None and not self.restarting:
            done = self.pilot.act(t_s, vehicle.rc_mode_switch)
            if done is not None:
                log.info("UAV %d: %s", self.spec.id, done)
        if vehicle.mode == modes.OFFBOARD:
            self.ever_offboard = True
            self.out_of_offboard_since_s = None
        elif self.out_of_offboard_since_s is None:
            self.out_of_offboard_since_s = t_s

    def settled(self, t_s: float, referee: Referee) -> bool:
        """Nothing more will happen to this UAV's score (see the module docstring)."""
        if self.spec.id in referee.down:
            return True
        if self.restarting:
            return False
        if not self.ever_offboard or (self.pilot is not None and self.pilot.wants_engage):
            return t_s > GROUNDED_AFTER_S and not self.ever_offboard  # the pilot cannot engage
        vehicle = self.vehicle
        if vehicle.mode == modes.OFFBOARD or self.out_of_offboard_since_s is None:
            return False
        if vehicle.mode in (modes.AUTO_LAND, modes.AUTO_RTL) and not vehicle.landed:
            return False  # PX4 is landing it
        return t_s - self.out_of_offboard_since_s >= SETTLE_S
