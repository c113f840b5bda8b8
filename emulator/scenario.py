"""The scenario as the emulator uses it: typed, validated, with defaults filled in.

The file format is SPEC §5.1 (TOML, SI units, angles in degrees, world z up);
``emulator.scenario_loader`` turns a file into these objects and refuses bad
input. Keys beyond SPEC §5.1 are extensions with defaults, so every SPEC file
stays valid.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from emulator.faults.schedule import FaultSpec
from emulator.realism.spec import RealismSpec

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class StraightPath:
    """A straight line from the origin along ``heading_deg`` (CCW from world x)."""

    heading_deg: float = 0.0


@dataclass(frozen=True)
class WaypointPath:
    """Straight legs through ``points`` (the first is the start), corners rounded.

    Each corner is replaced by a circular arc of ``corner_radius_m`` tangent to
    both legs, so heading, yaw rate and acceleration exist everywhere. With
    ``loop`` the path closes back to the first point and repeats; without it
    the rover goes on straight past the last point along the last leg.
    """

    points: tuple[Vec2, ...]
    loop: bool = False
    corner_radius_m: float = 0.5


@dataclass(frozen=True)
class SinePath:
    """y = amplitude · sin(2π x / wavelength) in a frame turned by ``heading_deg``."""

    amplitude_m: float
    wavelength_m: float = 20.0
    heading_deg: float = 0.0


@dataclass(frozen=True)
class StaircasePath:
    """Alternating legs: ``step_length_m`` along the heading, ``step_width_m`` to the left.

    ``step_width_m`` < 0 steps to the right. Corners are rounded with
    ``corner_radius_m`` like a waypoint path.
    """

    step_length_m: float
    step_width_m: float
    heading_deg: float = 0.0
    corner_radius_m: float = 1.0


PathSpec = StraightPath | WaypointPath | SinePath | StaircasePath


@dataclass(frozen=True)
class RoverSpec:
    """How the rover moves: a path and either a constant speed or a speed profile.

    ``speed_profile`` is ``((t_s, v_mps), ...)``, piecewise linear in time,
    held at its first value before the first point and at its last after the
    last. Exactly one of ``speed_mps`` / ``speed_profile`` is set.
    ``pad_height_m`` is the height of the pad's top surface above the ground.
    """

    path: PathSpec
    speed_mps: float | None = 1.0
    speed_profile: tuple[Vec2, ...] | None = None
    pad_height_m: float = 0.4
    pad_size_m: float = 1.0
    body_size_m: Vec2 = (1.6, 1.2)
    """The rover's solid body under the pad (length, width): touching it outside the pad
    is ``hit_rover``. Its top is the pad's height; it is at least as large as the pad."""


@dataclass(frozen=True)
class LandingPolicySpec:
    """When the rover says landing is safe (SPEC §5.1 ``[landing]``).

    "always": safe all the time. "straight-only": safe only after the rover
    has gone approximately straight (|yaw rate| ≤ ``max_yaw_rate_dps`` and
    |acceleration| ≤ ``max_accel_mps2``) for ``settle_s``; unsafe as soon as
    either bound is exceeded. ``headings_deg``, when given, further restricts
    "safe" to stretches whose heading is within ``heading_tolerance_deg`` of
    one of them (the paper's Fig. 8a/8b "land only on these sides").
    "route" (issue 15.4): the rover knows its path and broadcasts the landing
    window (``rover_link.landing_window``: straight where the lateral acceleration
    stays within ``straight_max_lateral_mps2`` and the yaw rate within
    ``straight_max_yaw_rate_dps``); safe while at least ``min_window_s`` of straight
    road is left ahead, and each UAV starts its last metre only where its descent fits.
    """

    policy: str = "always"
    max_yaw_rate_dps: float = 3.0
    max_accel_mps2: float = 0.5
    settle_s: float = 1.0
    headings_deg: tuple[float, ...] | None = None
    heading_tolerance_deg: float = 10.0
    min_window_s: float = 1.5
    straight_max_lateral_mps2: float = 3.5
    straight_max_yaw_rate_dps: float = 25.0


@dataclass(frozen=True)
class UavSpec:
    """One UAV: its start offset in the rover's frame at t = 0 and its goal after landing."""

    id: int
    offset_m: Vec3
    goal_m: Vec3 | None = None


@dataclass(frozen=True)
class VehicleSpec:
    """The emulated airframe and its autopilot, shared by every UAV of the scenario.

    The point mass follows attitude setpoints through a first-order lag
    (``attitude_tau_s``) limited in rate, like PX4's attitude loop;
    normalised thrust maps to force through ``hover_thrust`` (PX4's
    MPC_THR_HOVER): thrust = hover_thrust holds the weight.
    """

    mass_kg: float = 1.5
    hover_thrust: float = 0.5
    attitude_tau_s: float = 0.15
    thrust_tau_s: float = 0.05
    max_tilt_deg: float = 35.0
    max_tilt_rate_dps: float = 220.0
    max_yaw_rate_dps: float = 200.0
    drag_per_s: float = 0.25
    max_touchdown_speed_mps: float = 1.0


@dataclass(frozen=True)
class CameraSpec:
    width_px: int = 640
    height_px: int = 480
    hfov_deg: float = 90.0
    tilt_deg: float = 45.0
    rate_hz: float = 30.0


@dataclass(frozen=True)
class DisturbanceSpec:
    pixel_noise_px: float = 0.0
    frame_dropout: float = 0.0
    wind_mps: Vec2 = (0.0, 0.0)
    gust_std_mps: float = 0.0
    gust_tau_s: float = 2.0


@dataclass(frozen=True)
class SimSpec:
    """The fast-mode clock: physics step and companion control rate."""

    physics_dt_s: float = 0.005
    control_rate_hz: float = 50.0


@dataclass(frozen=True)
class Scenario:
    name: str
    seed: int
    max_time_s: float
    estimator: str
    rover: RoverSpec
    uavs: tuple[UavSpec, ...]
    landing: LandingPolicySpec = field(default_factory=LandingPolicySpec)
    camera: CameraSpec = field(default_factory=CameraSpec)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    vehicle: VehicleSpec = field(default_factory=VehicleSpec)
    sim: SimSpec = field(default_factory=SimSpec)
    realism: RealismSpec = field(default_factory=RealismSpec)
    faults: FaultSpec = field(default_factory=FaultSpec)
    description: str = ""
    source_path: str = ""
