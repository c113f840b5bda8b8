"""The log's channels: one topic per message kind and UAV, and the type each one carries.

Why one table: the recorder, the reader, replay and the plots must agree on
names and types; keeping them here means a new kind is added in one place.
Every channel also carries its kind and UAV in the channel metadata, so a
reader never has to parse topic strings.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

from companion.flight_log.config_record import ConfigRecord
from companion.messages import (
    AttitudeSetpoint,
    AutopilotTime,
    CameraFrame,
    ControlCommand,
    Detection,
    LandingFlag,
    ModeTransition,
    RoverState,
    TargetEstimate,
    VehicleTelemetry,
)

# Per-UAV kinds, in the order a control cycle writes them (inputs, then outputs).
CYCLE_KINDS: dict[str, type] = {
    "telemetry": VehicleTelemetry,
    "flag": LandingFlag,
    "rover_state": RoverState,
    "frame": CameraFrame,
    "detection": Detection,
    "estimate": TargetEstimate,
    "command": ControlCommand,
    "setpoint": AttitudeSetpoint,
    "mode_transition": ModeTransition,
}
TRUTH_UAV = "truth_uav"
TRUTH_ROVER = "truth_rover"
CONFIG = "config"
AUTOPILOT_TIME = "autopilot_time"
OTHER_KINDS: dict[str, type] = {
    TRUTH_UAV: VehicleTelemetry,
    TRUTH_ROVER: RoverState,
    CONFIG: ConfigRecord,
    AUTOPILOT_TIME: AutopilotTime,
}
KIND_TYPES: dict[str, type] = {**CYCLE_KINDS, **OTHER_KINDS}


@dataclass(frozen=True)
class Channel:
    """A topic and what identifies it: the message kind and the UAV (None for the rover's truth)."""

    topic: str
    kind: str
    uav_id: int | None

    @property
    def metadata(self) -> dict[str, str]:
        meta = {"kind": self.kind}
        if self.uav_id is not None:
            meta["uav_id"] = str(self.uav_id)
        return meta

    @classmethod
    def from_metadata(cls, topic: str, metadata: dict[str, str]) -> Channel | None:
        """The channel a log's channel metadata describes; None for channels we did not write."""
        kind = metadata.get("kind")
        if kind not in KIND_TYPES:
            return None
        uav = metadata.get("uav_id")
        return cls(topic, kind, None if uav is None else int(uav))


@functools.cache
def uav_channel(uav_id: int, kind: str) -> Channel:
    """``/uav1/telemetry``, ``/truth/uav1``, ``/config/uav1`` …"""
    if kind == TRUTH_UAV:
        return Channel(f"/truth/uav{uav_id}", kind, uav_id)
    if kind == CONFIG:
        return Channel(f"/config/uav{uav_id}", kind, uav_id)
    if kind == AUTOPILOT_TIME:
        return Channel(f"/uav{uav_id}/autopilot_time", kind, uav_id)
    if kind not in CYCLE_KINDS:
        raise KeyError(f"unknown message kind {kind!r}")
    return Channel(f"/uav{uav_id}/{kind}", kind, uav_id)


ROVER_TRUTH_CHANNEL = Channel("/truth/rover", TRUTH_ROVER, None)
