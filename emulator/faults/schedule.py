"""What is wrong when: the ``[faults]`` table of a scenario, and questions about a time.

Times are scenario seconds. A ``*_for_s`` of None means "for the rest of the
run". ``uav`` limits the per-UAV faults (camera, telemetry, pilot,
refusals, companion restart) to some UAVs; the rover's faults (its link,
its flag, its daemon) and the attacks are the rover's, so they hit every
UAV that listens.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any


@dataclass(frozen=True)
class FaultSpec:
    camera_freeze_at_s: float | None = None
    camera_stop_at_s: float | None = None
    camera_resume_at_s: float | None = None
    link_loss: float = 0.0
    link_latency_s: float = 0.0
    link_silent_at_s: float | None = None
    link_silent_for_s: float | None = None
    telemetry_loss_at_s: float | None = None
    telemetry_loss_for_s: float | None = None
    pilot_takeover_at_s: float | None = None
    offboard_refused: bool = False
    arming_refused: bool = False
    rover_unsafe_at_s: float | None = None
    rover_unsafe_for_s: float | None = None
    rover_restart_at_s: float | None = None
    companion_restart_at_s: float | None = None
    replay_attack_at_s: float | None = None
    forge_as_rover_at_s: float | None = None
    uav: tuple[int, ...] | None = None

    @property
    def any(self) -> bool:
        return self != FaultSpec()

    def applies_to(self, uav_id: int) -> bool:
        return self.uav is None or uav_id in self.uav

    def camera(self, uav_id: int, t_s: float) -> str:
        """ "ok", "frozen" (the last image again, fresh timestamps) or "stopped" (no frames)."""
        if not self.applies_to(uav_id) or _after(self.camera_resume_at_s, t_s):
            return "ok"
        if _after(self.camera_stop_at_s, t_s):
            return "stopped"
        if _after(self.camera_freeze_at_s, t_s):
            return "frozen"
        return "ok"

    def telemetry_lost(self, uav_id: int, t_s: float) -> bool:
        return self.applies_to(uav_id) and _within(
            self.telemetry_loss_at_s, self.telemetry_loss_for_s, t_s
        )

    def link_silent(self, t_s: float) -> bool:
        return _within(self.link_silent_at_s, self.link_silent_for_s, t_s)

    def rover_unsafe(self, t_s: float) -> bool:
        return _within(self.rover_unsafe_at_s, self.rover_unsafe_for_s, t_s)

    def injected(self) -> dict[str, Any]:
        """The result JSON's ``faults``: every key that differs from its default."""
        default = FaultSpec()
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value != getattr(default, f.name):
                out[f.name] = list(value) if isinstance(value, tuple) else value
        return out


def _after(at_s: float | None, t_s: float) -> bool:
    return at_s is not None and t_s >= at_s


def _within(at_s: float | None, for_s: float | None, t_s: float) -> bool:
    if at_s is None or t_s < at_s:
        return False
    return for_s is None or t_s < at_s + for_s
