"""What a run leaves for its plots: each UAV's track, mode and contact, the rover's track."""

from __future__ import annotations

from dataclasses import dataclass, field

from companion.messages import ModeTransition
from emulator.touchdown import Contact


@dataclass
class UavTrace:
    """What the plots need, sampled at the control rate."""

    t_s: list[float] = field(default_factory=list)
    position_m: list[tuple[float, float, float]] = field(default_factory=list)
    rel_position_m: list[tuple[float, float, float]] = field(default_factory=list)
    rel_velocity_mps: list[tuple[float, float, float]] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)
    transitions: list[ModeTransition] = field(default_factory=list)
    contact: Contact | None = None


@dataclass
class RunTrace:
    t_s: list[float] = field(default_factory=list)
    rover_position_m: list[tuple[float, float, float]] = field(default_factory=list)
    rover_heading_rad: list[float] = field(default_factory=list)
    landing_safe: list[bool] = field(default_factory=list)
    uavs: dict[int, UavTrace] = field(default_factory=dict)
