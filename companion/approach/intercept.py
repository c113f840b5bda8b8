"""The intercept profile: a reference the SDRE can follow from far behind a fast rover.

Hovering 8 m behind a rover that drives off at 20 m/s, the UAV is 20 m/s and
tens of metres (49 m at the peak, from rest, at full tilt) from its station.
Handed that error the SDRE regulator saturates the tilt for ten seconds and
then has to guess when to brake: it overshoots or arrives late, and the
descent it starts at t = 0 is aborted when the pad leaves the camera's view.

The intercept is a reference governor, like ``control.vertical_reference``
for the height: the regulator is unchanged, but it is handed a reference it
can follow. The reference is the UAV's station (``Station``: the paper's
waiting point behind the rover) minus an offset ``s`` that starts at the
UAV's whole error (the reference is where the UAV is, moving as it moves)
and is driven to zero along a braking curve the airframe can fly:

    ṡ_des = −ŝ · min(v_max, √(2 · a_stop · |s|)),

with s̈ bounded so the UAV's thrust acceleration stays inside its tilt
limit: following the reference takes a_uav = a_rover − s̈, plus the drag its
own speed costs (``drag_per_s``), and |a_uav + drag · v_uav| ≤ g·tan(θ_max)
is what a tilt limit allows. a_stop is what is left for braking once the
target's own drag and acceleration are paid (at 20 m/s the default airframe
brakes at 11.9 m/s², drag helping, but accelerates at only 1.9 m/s²), times
``stop_fraction``: the attitude loop's lag and a blind prediction's error
need room.

The SDRE then regulates the error to the reference — small, in its linear
range — and is fed the reference's acceleration as the rover's. While the
intercept is flown the UAV holds its station height and does not start a
descent (``intercepting``): a descent only begins from the station with the
pad in view, as on the paper's slow paths. The intercept engages when the
rover is fast (``engage_rover_speed_mps``: the paper's 1–4 m/s rovers never
engage it) and the UAV is off its station by more than the regulator closes
by itself without losing the pad (``engage_distance_m``,
``engage_speed_mps``); it ends once the offset is gone and the UAV is at its
station.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from companion.control.error_state import GlideCone, Station, reference_offset
from companion.messages import FlightMode, TargetEstimate, VehicleTelemetry

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class InterceptConfig:
    """When an intercept is flown and how hard (defaults measured on the 20 and 30.6 m/s roads)."""

    enabled: bool = True
    drag_per_s: float = 0.25
    """The airframe's linear drag (PX4's EKF2_MCOEF); the default airframe's."""
    engage_rover_speed_mps: float = 6.0
    engage_after_s: float = 0.5
    """How long the rover must look fast before the intercept engages: a vision-only
    filter's first fixes, taken while the UAV pitches, can show a 2 m/s rover at 9 m/s."""
    slow_rover_speed_mps: float = 4.0
    """Below this the intercept ends whatever its state: the regulator alone lands on the
    paper's 1–4 m/s rovers, and an intercept engaged on a wrong estimate must not hold off
    their descent for ever."""
    engage_distance_m: float = 5.0
    engage_speed_mps: float = 4.0
    tilt_fraction: float = 0.97
    stop_fraction: float = 0.6
    max_closing_mps: float = 15.0
    rate_gain_per_s: float = 3.0
    tilt_time_s: float = 0.35
    max_lag_m: float = 2.0
    max_lag_mps: float = 2.0
    done_distance_m: float = 1.0
    done_speed_mps: float = 1.0


@dataclass(frozen=True)
class Airframe:
    """What the profile needs of the airframe: its tilt limit and its linear drag."""

    max_tilt_deg: float = 35.0
    drag_per_s: float = 0.0


def _clamp_to_disk(vector: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """The point of the disk (centre, radius) nearest ``vector``."""
    offset = vector - centre
    norm = float(np.hypot(offset[0], offset[1]))
    if norm <= radius:
        return vector
    return centre + offset * (radius / norm)


def stopping_acceleration(direction: np.ndarray, need: np.ndarray, available: float) -> float:
    """Largest a with |need − a·direction| ≤ available (unit ``direction``): braking along it.

    ``need`` is the thrust acceleration the UAV spends just to keep pace
    with the target (its acceleration plus the drag at its speed); what is
    left of the tilt's ``available`` acceleration along ``direction`` brakes.
    """
    along = float(need @ direction)
    across2 = float(need @ need) - along * along
    if across2 >= available * available:
        return max(0.0, along)
    return max(0.0, along + math.sqrt(available * available - across2))


class InterceptProfile:
    """The governor's offset s (world, horizontal) and its rate, stepped once per control cycle."""

    def __init__(self, config: InterceptConfig, station: Station, airframe: Airframe) -> None:
        self.config = config
        self.station = station
        self.airframe = airframe
        self.active = False
        self.offset_m = np.zeros(2)
        self.rate_mps = np.zeros(2)
        self.accel_mps2 = np.zeros(2)
        self._last_t_s: float | None = None
        self._fast_since_s: float | None = None
        self.engaged_count = 0

    @property
    def available_mps2(self) -> float:
        """The horizontal thrust acceleration the profile may plan with."""
        tilt = math.radians(self.airframe.max_tilt_deg)
        return GRAVITY_MPS2 * math.tan(tilt) * self.config.tilt_fraction

    def reset(self) -> None:
        """Back to no intercept (the rover's fast-since clock survives: it is not ours)."""
        self.active = False
        self.offset_m = np.zeros(2)
        self.rate_mps = np.zeros(2)
        self.accel_mps2 = np.zeros(2)
        self._last_t_s = None

    def station_error(self, estimate: TargetEstimate) -> tuple[np.ndarray, np.ndarray]:
        """Station − UAV: horizontal position and velocity (world), as the regulator sees them."""
        rel_p, rel_v, _ = reference_offset(
            FlightMode.HOVER_TRACK, estimate, self.station, GlideCone()
        )
        return rel_p[:2].copy(), rel_v[:2].copy()

    def update(
        self,
        mode: FlightMode,
        telemetry: VehicleTelemetry,
        estimate: TargetEstimate | None,
        close_tracking: bool = False,
    ) -> bool:
        """Engage, step or end the intercept on this cycle's inputs; True while it is flown.

        ``close_tracking``: the UAV is cleared and sees the pad, so the regulator
        holds it close behind the pad (``CloseTrack``, ~2 m), not at the station
        8 m back. The intercept does not engage then: measured against the
        station such a UAV is always 6 m "off", and an intercept pulling it back
        there braked it hard, lost the pad from the camera and aborted the
        descent that followed (30.6 m/s road, measured).
        """
        cfg = self.config
        if not cfg.enabled or mode is not FlightMode.HOVER_TRACK or estimate is None:
            self.reset()
            if estimate is None:
                self._fast_since_s = None
            return False
        error, error_rate = self.station_error(estimate)
        # The rover's speed, not the station's: in a corner the station swings round at
        # 8 m × the yaw rate (16 m/s on the paper's 5 m square at 1 m/s), and no intercept
        # is needed to wait there.
        rover_v = np.array(estimate.rel_velocity_mps[:2]) + telemetry.velocity_mps[:2]
        rover_speed = float(np.hypot(*rover_v))
        if rover_speed <= cfg.engage_rover_speed_mps:
            self._fast_since_s = None
        elif self._fast_since_s is None:
            self._fast_since_s = telemetry.t_s
        if self.active and rover_speed < cfg.slow_rover_speed_mps:
            self.reset()
        if not self.active:
            # A rover fast for a while and a UAV off its station.
            fast_rover = (
                self._fast_since_s is not None
                and telemetry.t_s - self._fast_since_s >= cfg.engage_after_s
            )
            off_station = (
                float(np.hypot(*error)) > cfg.engage_distance_m
                or float(np.hypot(*error_rate)) > cfg.engage_speed_mps
            )
            if close_tracking or not (fast_rover and off_station):
                self._last_t_s = telemetry.t_s
                return False
            # The reference starts where the UAV is, moving as it moves: zero error.
            self.active = True
            self.engaged_count += 1
            self.offset_m, self.rate_mps = error, error_rate
            self.accel_mps2 = np.zeros(2)
            self._last_t_s = telemetry.t_s
            return True
        dt = 0.0 if self._last_t_s is None else max(0.0, telemetry.t_s - self._last_t_s)
        self._last_t_s = telemetry.t_s
        self._step(dt, telemetry, estimate, error_rate)
        self._bound_lag(error, error_rate)
        # Over once the reference is at the station and so is the UAV: what is left the
        # regulator closes in its linear range, with the pad ahead of the camera.
        at_station = (
            float(np.hypot(*error)) < cfg.done_distance_m
            and float(np.hypot(*error_rate)) < cfg.done_speed_mps
        )
        if at_station and float(np.hypot(*self.offset_m)) < cfg.done_distance_m:
            self.reset()
            self._last_t_s = telemetry.t_s
            return False
        return True

    def _bound_lag(self, error: np.ndarray, error_rate: np.ndarray) -> None:
        """Keep the reference within ``max_lag`` of the UAV (position and rate).

        A UAV that cannot follow (wind, a hover thrust off, the first
        half-second of tilting) would otherwise see an error growing until
        the regulator saturates — the governor's whole point lost. The
        reference waits for it instead; the braking curve is re-planned
        from there on the next cycle.
        """
        cfg = self.config
        for value, target, limit in (
            (self.offset_m, error, cfg.max_lag_m),
            (self.rate_mps, error_rate, cfg.max_lag_mps),
        ):
            lag = target - value
            norm = float(np.hypot(*lag))
            if norm > limit:
                value += lag * (1.0 - limit / norm)

    def _step(
        self,
        dt: float,
        telemetry: VehicleTelemetry,
        estimate: TargetEstimate,
        error_rate: np.ndarray,
    ) -> None:
        cfg, drag = self.config, self.airframe.drag_per_s
        available = self.available_mps2
        v_uav = np.array(telemetry.velocity_mps[:2], dtype=float)
        a_target = np.array(estimate.rover_acceleration_mps2[:2], dtype=float)
        s, s_dot = self.offset_m, self.rate_mps
        distance = float(np.hypot(*s))
        if distance > 1e-6:
            direction = s / distance
            # Braking ends with the UAV at the target's speed: plan with the drag there.
            v_target = v_uav + error_rate
            a_stop = stopping_acceleration(direction, a_target + drag * v_target, available)
            closing = min(
                cfg.max_closing_mps, math.sqrt(2.0 * cfg.stop_fraction * a_stop * distance)
            )
            wanted_rate = -closing * direction
            # On the curve the rate itself changes by a_plan (d/dt √(2·a·d) = −a when
            # ḋ = −√(2·a·d)): fed forward, the gain only corrects the departure from it.
            speed_in = max(0.0, -float(s_dot @ direction))
            curve = closing < cfg.max_closing_mps and closing > 1e-6
            follow = cfg.stop_fraction * a_stop * min(1.0, speed_in / closing) if curve else 0.0
        else:
            wanted_rate, direction, follow = np.zeros(2), np.zeros(2), 0.0
        wanted = cfg.rate_gain_per_s * (wanted_rate - s_dot) + follow * direction
        # An attitude loop turns the thrust from full forward to full back in ``tilt_time``,
        # not at once: the reference's acceleration changes no faster.
        step = 2.0 * available * dt / cfg.tilt_time_s
        wanted = _clamp_to_disk(wanted, self.accel_mps2, step)
        # Following the reference costs the UAV a_target − s̈ plus its drag: keep that in the
        # tilt's disk.
        s_ddot = _clamp_to_disk(wanted, a_target + drag * v_uav, available)
        self.accel_mps2 = s_ddot
        self.rate_mps = s_dot + s_ddot * dt
        self.offset_m = s + self.rate_mps * dt

    def shaped(self, estimate: TargetEstimate) -> TargetEstimate:
        """The estimate with the pad moved by the remaining offset: the regulator's reference."""
        if not self.active:
            return estimate
        (px, py, pz), (vx, vy, vz) = estimate.rel_position_m, estimate.rel_velocity_mps
        ax, ay, az = estimate.rover_acceleration_mps2
        s, s_dot, s_ddot = self.offset_m, self.rate_mps, self.accel_mps2
        return replace(
            estimate,
            rel_position_m=(px - float(s[0]), py - float(s[1]), pz),
            rel_velocity_mps=(vx - float(s_dot[0]), vy - float(s_dot[1]), vz),
            rover_acceleration_mps2=(ax - float(s_ddot[0]), ay - float(s_ddot[1]), az),
        )
