"""The typed, timestamped messages that join the companion's stages, defined once.

Pipeline: CameraFrame → Detection → TargetEstimate → ControlCommand →
AttitudeSetpoint, with VehicleTelemetry from the autopilot and the rover's
messages (re-exported from ``rover_link.messages``). Stages take messages and
return messages; the log records exactly these.

Conventions inside: world frame x, y horizontal, z **up**; body frame x
forward, y left, z up (FLU), so a positive pitch tilts the nose down and
accelerates forward, a positive roll lifts the left side and accelerates to
the right. PX4's NED/FRD appears only at the MAVLink boundary. Times are
seconds on the producer's clock (simulated clock in fast mode).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from rover_link.messages import LandingFlag, RoverState, UavPhase, UavStatus, Vec3

__all__ = [
    "AttitudeSetpoint",
    "AutopilotTime",
    "CameraFrame",
    "ControlCommand",
    "Detection",
    "FlightMode",
    "LandingFlag",
    "ModeTransition",
    "RoverState",
    "TargetEstimate",
    "UavPhase",
    "UavStatus",
    "Vec3",
    "VehicleTelemetry",
]


@dataclass(frozen=True, slots=True)
class VehicleTelemetry:
    """The vehicle's own state as the autopilot reports it, in the world frame."""

    t_s: float
    position_m: Vec3
    velocity_mps: Vec3
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    armed: bool = True
    landed: bool = False
    flight_mode: str = ""
    """The autopilot's mode as MAVSDK names it ("OFFBOARD", "POSCTL", "HOLD", "LAND",
    "RETURN_TO_LAUNCH", ...); "" where no autopilot reports one."""


@dataclass(frozen=True, slots=True, eq=False)
class CameraFrame:
    """One image with the time it was captured (not the time it arrived)."""

    t_s: float
    image_bgr: np.ndarray
    seq: int = 0


@dataclass(frozen=True, slots=True)
class Detection:
    """Where the red target is in one frame, or that it is not there."""

    t_s: float
    found: bool
    pixel_xy: tuple[float, float] | None = None
    area_px: float = 0.0
    outline_px: tuple[float, ...] = ()
    """The blob's boundary as a polygon, its vertices flat (u0, v0, u1, v1, … in pixels:
    a log's JSON schema, which Foxglove reads, has no arrays of arrays). Under
    perspective the image centroid is not the image of the disc's centre — the near
    half looks larger, which pulls it toward the UAV, more the lower the UAV flies;
    mapped to the ground, the outline's own centroid is the centre. Empty where a
    detector gives none."""
    clipped: bool = False
    """The blob runs off the frame's edge: ``outline_px`` is then only the part of the disc's
    edge inside the frame (an open arc, not a polygon) and ``pixel_xy``/``area_px`` are the
    visible part's, not the disc's. Low over the pad the forward-tilted camera cuts the
    disc's near half off (at 1 m up, a centred UAV sees none of it whole); the estimator
    fits the known disc to the arc on the ground (``clipped_disc``)."""


@dataclass(frozen=True, slots=True)
class TargetEstimate:
    """The pad relative to the UAV (pad − UAV, world frame) and the rover's motion.

    ``source`` says which estimator made it ("truth", "vision",
    "cooperative"); ``valid`` is False while the target is lost and the
    estimate is a prediction too old to fly on. ``fix_age_s`` is how long
    ago the last measurement of the pad was taken (0 for a state that is
    measured every cycle): the automaton stops a descent on a prediction.
    """

    t_s: float
    source: str
    rel_position_m: Vec3
    rel_velocity_mps: Vec3
    rover_acceleration_mps2: Vec3
    rover_heading_rad: float
    rover_yaw_rate_radps: float
    valid: bool = True
    fix_age_s: float = 0.0
    position_cov_m2: tuple[float, float, float] | None = None
    """The horizontal position's covariance (xx, xy, yy, m²) where the estimator has one
    (the Kalman filter's); None for an exact state (truth). Shown, never flown on."""
    rover_held: bool = False
    """Not ``valid`` (the camera lost the pad) but carried by the rover's own broadcast
    tightly enough to find it again: the target is out of view, not lost (cooperative
    estimator). The automaton's lost-target timer does not run; a descent still needs
    a fresh camera fix."""


class FlightMode(enum.Enum):
    """The per-UAV hybrid automaton of the paper's Fig. 5a, plus what follows touchdown."""

    HOVER_TRACK = "hover_track"
    LAND = "land"
    LANDED = "landed"
    TAKEOFF = "takeoff"
    GOAL = "goal"
    ABORTED = "aborted"


@dataclass(frozen=True, slots=True)
class ModeTransition:
    """One switch of the automaton, with the reason it happened."""

    t_s: float
    uav_id: int
    from_mode: FlightMode
    to_mode: FlightMode
    reason: str


@dataclass(frozen=True, slots=True)
class ControlCommand:
    """One SDRE step: the error state X, the gains, and the virtual input U.

    X = [e_x, ė_x, e_y, ė_y, e_z, ė_z, e_ψ] in the UAV's heading frame
    (errors are reference − UAV); U = [u1, u2, u3, u4] are relative
    accelerations and the relative yaw rate (eq. 11).
    """

    t_s: float
    mode: FlightMode
    error_state: tuple[float, ...]
    q_diag: tuple[float, ...]
    gains: tuple[float, ...]
    u: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class AttitudeSetpoint:
    """What is streamed to the autopilot: attitude + normalised thrust.

    Roll and pitch in FLU convention (see module docstring); ``yaw_rad`` is
    the absolute heading the autopilot should hold, ``yaw_rate_radps`` the
    rate it was derived from; ``thrust`` is PX4's normalised 0..1.
    """

    t_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    yaw_rate_radps: float
    thrust: float


@dataclass(frozen=True, slots=True)
class AutopilotTime:
    """One reading of the autopilot's clocks against ours: what lines a log up with PX4's .ulg.

    ``t_s`` is our clock when the reading arrived; ``boot_time_us`` PX4's time
    since boot (its ``hrt_absolute_time``, the ``timestamp`` of every ULog
    message); ``unix_time_us`` PX4's UTC time (0 while it has none, e.g. no
    GNSS fix); ``source`` the MAVLink message it came from ("SYSTEM_TIME" or
    "TIMESYNC"). Each reading is late by the link's latency (about a
    millisecond on a serial link), so a reader takes the median of many.
    """

    t_s: float
    boot_time_us: int
    unix_time_us: int = 0
    source: str = "SYSTEM_TIME"
