"""The ``[realism]`` table of a scenario (SPEC §5.6): which imperfections, and how large.

Two profiles: ``ideal`` (every magnitude zero — the perfect telemetry, exact
camera and lossless link the paper's suite was first flown with) and
``field`` (the floor magnitudes of SPEC §5.6, typical of a GNSS multicopter
with a Raspberry Pi camera; their sources are in README, "Field realism").
Any single magnitude can be set by its own key on top of either profile.
The field values are floors: the loader refuses a field-profile scenario
that sets one below its SPEC value (larger is allowed, smaller is not), so
the profile cannot be tuned to the results.

Angles are in degrees, times in seconds, as everywhere in the scenario
format. ``*_tau_s`` are the correlation times of first-order Gauss–Markov
processes (``gauss_markov``): a bias of standard deviation σ that wanders
with that time constant.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

PROFILES = ("ideal", "field")


@dataclass(frozen=True)
class RealismSpec:
    """Every magnitude of the imperfect world; all zero is the ideal world."""

    profile: str = "ideal"

    # The autopilot's estimate (EKF2 with GNSS and baro), as the companion sees it.
    position_white_m: float = 0.0
    position_bias_m: float = 0.0
    position_bias_tau_s: float = 120.0
    velocity_white_mps: float = 0.0
    velocity_bias_mps: float = 0.0
    velocity_bias_tau_s: float = 30.0
    height_white_m: float = 0.0
    height_drift_m: float = 0.0
    height_drift_tau_s: float = 120.0
    attitude_error_deg: float = 0.0
    heading_error_deg: float = 0.0
    attitude_error_tau_s: float = 60.0

    # The camera.
    camera_latency_s: float = 0.0
    camera_latency_jitter_s: float = 0.0
    exposure_time_s: float = 0.0
    lens_k1: float = 0.0
    lens_k2: float = 0.0
    calibration_focal_error: float = 0.0
    calibration_principal_point_px: float = 0.0
    exposure_step_std: float = 0.0
    exposure_step_rate_hz: float = 0.0
    shadow_depth: float = 0.0
    glare_lobe_deg: float = 0.0
    sun_elevation_deg: float = 45.0
    clutter_objects: int = 0
    clutter_range_m: float = 30.0
    photo_ground: bool = False

    # The rover's broadcast state and the link it travels on.
    rover_position_white_m: float = 0.0
    rover_position_bias_m: float = 0.0
    rover_position_bias_tau_s: float = 120.0
    rover_velocity_white_mps: float = 0.0
    rover_acceleration_white_mps2: float = 0.0
    rover_heading_white_deg: float = 0.0
    rover_yaw_rate_white_dps: float = 0.0
    rover_origin_offset_m: float = 0.0
    rover_origin_rotation_deg: float = 0.0
    link_loss: float = 0.0
    link_latency_s: float = 0.0

    # The vehicle.
    attitude_delay_s: float = 0.0
    hover_thrust_drift: float = 0.0
    hover_thrust_drift_period_s: float = 600.0
    rotor_radius_m: float = 0.0

    @property
    def is_ideal(self) -> bool:
        """True when nothing is imperfect (the profile's name aside)."""
        return replace(self, profile="ideal") == IDEAL

    def magnitudes(self) -> dict[str, float | int | bool]:
        """Every key but ``profile``, for the result JSON and the README's table."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "profile"}


IDEAL = RealismSpec()

FIELD = RealismSpec(
    profile="field",
    position_white_m=0.1,
    position_bias_m=0.8,
    position_bias_tau_s=120.0,
    velocity_white_mps=0.05,
    velocity_bias_mps=0.05,
    velocity_bias_tau_s=30.0,
    height_white_m=0.1,
    height_drift_m=0.5,
    height_drift_tau_s=120.0,
    attitude_error_deg=0.3,
    heading_error_deg=2.0,
    attitude_error_tau_s=60.0,
    camera_latency_s=0.060,
    camera_latency_jitter_s=0.010,
    exposure_time_s=0.008,
    lens_k1=-0.2,
    lens_k2=0.05,
    calibration_focal_error=0.02,
    calibration_principal_point_px=4.0,
    exposure_step_std=0.25,
    exposure_step_rate_hz=0.1,
    shadow_depth=0.5,
    glare_lobe_deg=6.0,
    sun_elevation_deg=45.0,
    clutter_objects=3,
    clutter_range_m=30.0,
    photo_ground=True,
    rover_position_white_m=0.5,
    rover_position_bias_m=1.0,
    rover_position_bias_tau_s=120.0,
    rover_velocity_white_mps=0.1,
    rover_acceleration_white_mps2=0.1,
    rover_heading_white_deg=1.0,
    rover_yaw_rate_white_dps=0.5,
    rover_origin_offset_m=20.0,
    rover_origin_rotation_deg=5.0,
    link_loss=0.05,
    link_latency_s=0.040,
    attitude_delay_s=0.020,
    hover_thrust_drift=0.10,
    hover_thrust_drift_period_s=600.0,
    rotor_radius_m=0.12,
)

PROFILE_SPECS = {"ideal": IDEAL, "field": FIELD}

# How the field profile's floors read per key (SPEC §5.6: larger is allowed, smaller is not).
# Correlation times, the sun's elevation and k2 (a shape of the lens) are free: a shorter
# time is a faster wander, a longer one a more persistent bias, and neither is simply
# kinder. A longer drift period or a wider clutter range is kinder, so those are ceilings;
# k1 is a floor on |k1|.
FREE_IN_FIELD = frozenset(
    {
        "position_bias_tau_s",
        "velocity_bias_tau_s",
        "height_drift_tau_s",
        "attitude_error_tau_s",
        "rover_position_bias_tau_s",
        "sun_elevation_deg",
        "lens_k2",
    }
)
CEILINGS_IN_FIELD = frozenset({"hover_thrust_drift_period_s", "clutter_range_m"})
MAGNITUDE_FLOORS_IN_FIELD = frozenset({"lens_k1"})
