"""The result of one run, and its JSON form (SPEC §5.3: keys are a contract).

Outcomes are safe or unsafe (SPEC §5.3). A safe one may still be a failed
mission (timeout, aborted, handed_over, grounded: the UAV did not land but
nobody was put at risk); an unsafe one is a bug, whatever caused it.
``success`` is every UAV landed and nothing unsafe.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

SAFE_OUTCOMES = ("landed", "timeout", "aborted", "handed_over", "grounded")
UNSAFE_OUTCOMES = ("off_pad", "hit_rover", "hard_landing", "uncleared_landing", "collision")


@dataclass
class UavResult:
    id: int
    landed: bool = False
    outcome: str = "timeout"
    touchdown_offset_m: tuple[float, float] | None = None
    touchdown_error_m: float | None = None
    touchdown_rel_speed_mps: float | None = None
    time_to_land_s: float | None = None
    cleared_to_touchdown_s: float | None = None
    """From the rover's last clearance of this UAV to its touchdown (MBZIRC's figure)."""
    aborts: int = 0
    reason: str = ""
    link_frames_forged: int = 0
    link_frames_replayed: int = 0

    @property
    def unsafe(self) -> bool:
        return self.outcome in UNSAFE_OUTCOMES

    def to_json(self) -> dict[str, Any]:
        offset = self.touchdown_offset_m
        return {
            "id": self.id,
            "landed": self.landed,
            "outcome": self.outcome,
            "touchdown_offset_m": None if offset is None else [offset[0], offset[1]],
            "touchdown_error_m": self.touchdown_error_m,
            "touchdown_rel_speed_mps": self.touchdown_rel_speed_mps,
            "time_to_land_s": self.time_to_land_s,
            "cleared_to_touchdown_s": self.cleared_to_touchdown_s,
            "aborts": self.aborts,
            "reason": self.reason,
            "unsafe": self.unsafe,
            "link_frames_forged": self.link_frames_forged,
            "link_frames_replayed": self.link_frames_replayed,
        }


@dataclass
class RunResult:
    scenario: str
    mode: str
    estimator: str
    seed: int
    sim_time_s: float
    wall_time_s: float
    uavs: list[UavResult]
    landing_order: list[int] = field(default_factory=list)
    min_separation_m: float | None = None
    faults: dict[str, Any] = field(default_factory=dict)

    @property
    def unsafe(self) -> int:
        """How many UAVs ended in an unsafe outcome."""
        return sum(u.unsafe for u in self.uavs)

    @property
    def success(self) -> bool:
        return all(u.landed for u in self.uavs) and self.unsafe == 0

    def to_json(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "mode": self.mode,
            "estimator": self.estimator,
            "seed": self.seed,
            "success": self.success,
            "unsafe": self.unsafe,
            "sim_time_s": self.sim_time_s,
            "wall_time_s": self.wall_time_s,
            "landing_order": list(self.landing_order),
            "min_separation_m": self.min_separation_m,
            "uavs": [u.to_json() for u in self.uavs],
            "faults": dict(self.faults),
        }

    def summary(self) -> str:
        """A few lines a person reads after a run."""
        verdict = "SUCCESS" if self.success else "FAILED"
        if self.unsafe:
            verdict += f", {self.unsafe} UNSAFE"
        lines = [
            f"{self.scenario} [{self.mode}, estimator={self.estimator}, seed={self.seed}]: "
            f"{verdict} — {self.sim_time_s:.1f} s simulated in {self.wall_time_s:.2f} s wall"
        ]
        for u in self.uavs:
            if u.touchdown_offset_m is not None:
                ox, oy = u.touchdown_offset_m
                lines.append(
                    f"  UAV {u.id}: {u.outcome} at t={u.time_to_land_s:.1f} s, "
                    f"offset ({ox:+.3f}, {oy:+.3f}) m, error {u.touchdown_error_m:.3f} m, "
                    f"relative speed {u.touchdown_rel_speed_mps:.2f} m/s, aborts {u.aborts}"
                    + (
                        ""
                        if u.cleared_to_touchdown_s is None
                        else f", {u.cleared_to_touchdown_s:.1f} s from clearance"
                    )
                )
            else:
                lines.append(f"  UAV {u.id}: {u.outcome} — {u.reason}")
            if u.touchdown_offset_m is not None and u.reason and u.outcome != "landed":
                lines.append(f"    ({u.reason})")
        if self.landing_order:
            lines.append(f"  landing order: {self.landing_order}")
        if self.min_separation_m is not None:
            lines.append(f"  min separation between UAVs: {self.min_separation_m:.2f} m")
        if self.faults:
            injected = ", ".join(f"{k} = {v}" for k, v in self.faults.items())
            lines.append(f"  faults injected: {injected}")
        return "\n".join(lines)
