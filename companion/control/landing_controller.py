"""The SDRE landing controller: one step from (mode, telemetry, estimate) to a setpoint.

Every control step re-evaluates Q(X) at the current error state and re-solves
the Riccati equation (closed form on the hot path; scipy's CARE when
``use_care`` is set, which must give the same gains), then maps
U* = −R⁻¹BᵀP X to attitude and thrust (eq. 12–14).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion.control.attitude_mapping import GRAVITY_MPS2, AttitudeLimits, attitude_from_input
from companion.control.disturbance_observer import DisturbanceObserver
from companion.control.error_state import (
    CloseTrack,
    GlideCone,
    Station,
    error_state,
    rotate_to_heading,
)
from companion.control.ground_effect import ground_effect_factor
from companion.control.sdre_gains import care_gains, closed_form_gains, gain_vector
from companion.control.sdre_weights import R_DIAG, SdreWeights, q_of_state
from companion.control.vertical_reference import DescentLimits, VerticalReference
from companion.messages import (
    AttitudeSetpoint,
    ControlCommand,
    FlightMode,
    TargetEstimate,
    VehicleTelemetry,
)


@dataclass(frozen=True)
class ControllerConfig:
    weights: SdreWeights = field(default_factory=SdreWeights)
    limits: AttitudeLimits = field(default_factory=AttitudeLimits)
    cone: GlideCone = field(default_factory=GlideCone)
    descent: DescentLimits = field(default_factory=DescentLimits)
    close_track: CloseTrack = field(default_factory=CloseTrack)
    disturbance_tau_s: float = 1.0
    use_care: bool = False
    rotor_radius_m: float = 0.0
    """The airframe's rotor radius (0: no ground-effect compensation, see ``ground_effect``)."""


class SdreLandingController:
    """Stateful only in the disturbance observer, the height reference and the last thrust."""

    def __init__(self, config: ControllerConfig, station: Station) -> None:
        self.config = config
        self.station = station
        # The observer's bound: what the tilt can ever compensate, at least 4 m/s². Drag alone
        # is 5 m/s² at 20 m/s on the default airframe (0.25/s), and a 4 m/s² bound left the
        # missing 1 m/s² to a 2 m position error: the UAV paced behind the pad for ever.
        tilt = math.radians(config.limits.max_tilt_deg)
        bound = max(DisturbanceObserver.DEFAULT_MAX_MPS2, GRAVITY_MPS2 * math.tan(tilt))
        self.observer = DisturbanceObserver(config.disturbance_tau_s, bound)
        self._last_thrust = config.limits.hover_thrust
        self.vertical = VerticalReference(config.descent)
        self._last_mode: tuple[FlightMode, bool] | None = None
        self._hold_height_m = station.height_m

    def gains_for(
        self, x: np.ndarray, height_m: float | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(Q diagonal, K) at error state ``x`` (and height above the pad, see ``q_of_state``)."""
        q_diag = q_of_state(x, self.config.weights, height_m)
        solve = care_gains if self.config.use_care else closed_form_gains
        return q_diag, solve(q_diag, R_DIAG)

    def step(
        self,
        mode: FlightMode,
        telemetry: VehicleTelemetry,
        estimate: TargetEstimate,
        cleared: bool = False,
        wait_low: bool = False,
        straight_left_s: float | None = None,
    ) -> tuple[ControlCommand, AttitudeSetpoint]:
        """One control cycle; ``cleared``: this UAV is next to land, so it hovers close.

        ``wait_low``: the rover knows its route (a landing window) and says "unsafe", so
        this is a stretch it cannot land on (a corner) that ends, and the cleared UAV
        waits it out at the close track's lowest height instead of the one it had when
        the flag dropped. On the staircase at 5 m/s the straight legs are 4 s long: held
        where the flag found it, the UAV came down 10 m → 5.5 → 2.5 → 1 m over three legs
        (21 s) before its first try at the last metre. ``straight_left_s``: the straight
        road the rover has left, from the same window (``GlideCone.short_leg_s``).
        """
        cfg = self.config
        disturbance = self.observer.update(
            telemetry.t_s,
            np.array(telemetry.velocity_mps),
            (telemetry.roll_rad, telemetry.pitch_rad, telemetry.yaw_rad),
            self._last_thrust,
            cfg.limits.hover_thrust,
        )
        height = -estimate.rel_position_m[2]
        hover_close = mode is FlightMode.HOVER_TRACK and cleared
        if (mode, hover_close) != self._last_mode:
            self.vertical.reset()
            self._last_mode = (mode, hover_close)
            self._hold_height_m = height
        if hover_close and wait_low:
            self._hold_height_m = min(self._hold_height_m, cfg.close_track.min_height_m)
        x = error_state(
            mode,
            telemetry,
            estimate,
            self.station,
            cfg.cone,
            self.vertical,
            self._hold_height_m,
            cfg.close_track if hover_close else None,
            straight_left_s,
        )
        q_diag, gains = self.gains_for(x, height)
        u = -gains @ x
        # The reference's own acceleration (rover) minus what the model misses.
        feedforward = np.array(estimate.rover_acceleration_mps2, dtype=float) - disturbance
        ff_x, ff_y = rotate_to_heading(feedforward[0], feedforward[1], telemetry.yaw_rad)
        attitude = attitude_from_input(
            (float(u[0]), float(u[1]), float(u[2]), float(u[3])),
            (ff_x, ff_y, float(feedforward[2])),
            estimate.rover_yaw_rate_radps,
            telemetry.yaw_rad,
            cfg.limits,
        )
        thrust = attitude.thrust
        if cfg.rotor_radius_m > 0.0 and mode is FlightMode.LAND:
            factor = ground_effect_factor(cfg.rotor_radius_m, height)
            thrust = max(cfg.limits.min_thrust, thrust / factor)
        # The observer is told the thrust before the ground-effect division: the extra lift
        # the division cancels is not a disturbance it should learn.
        self._last_thrust = attitude.thrust
        command = ControlCommand(
            t_s=telemetry.t_s,
            mode=mode,
            error_state=tuple(float(v) for v in x),
            q_diag=tuple(float(v) for v in q_diag),
            gains=gain_vector(gains),
            u=(float(u[0]), float(u[1]), float(u[2]), float(u[3])),
        )
        setpoint = AttitudeSetpoint(
            t_s=telemetry.t_s,
            roll_rad=attitude.roll_rad,
            pitch_rad=attitude.pitch_rad,
            yaw_rad=attitude.yaw_rad,
            yaw_rate_radps=attitude.yaw_rate_radps,
            thrust=thrust,
        )
        return command, setpoint
