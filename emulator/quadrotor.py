"""Point-mass quadrotor flown the way PX4's attitude loop would fly it.

The companion streams attitude + normalised thrust setpoints; PX4 tracks the
attitude with a fast inner loop and the motors deliver the thrust. We model
that as: attitude following its setpoint with a first-order lag, limited in
tilt and in rate; thrust through a first-order motor lag and mapped to force
through the hover-thrust value (thrust = hover_thrust holds the weight); then
a point mass with linear drag against the air (so wind pushes it). Frames:
world z up, body FLU (see ``companion.messages``).

The field profile (``emulator.realism``, SPEC §5.6) adds what a real
airframe does on top: the attitude loop acts on a setpoint ``attitude_delay_s``
old (the link, the mixer, the ESCs), the thrust that holds the weight grows
as the battery sags (``hover_thrust_drift`` over ``hover_thrust_drift_period_s``),
and within a few rotor radii of a surface the rotors push harder (ground
effect, Cheeseman & Bennett 1955: T_IGE / T_OGE = 1 / (1 − (r / 4z)²)).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from companion.control.ground_effect import ground_effect_factor
from companion.messages import AttitudeSetpoint, VehicleTelemetry
from emulator.realism.autopilot_estimate import flown_setpoint
from emulator.realism.spec import IDEAL, RealismSpec
from emulator.scenario import VehicleSpec

GRAVITY_MPS2 = 9.80665


def wrap_angle(angle_rad: float) -> float:
    """Angle in [−π, π)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def body_z_axis_tuple(
    roll_rad: float, pitch_rad: float, yaw_rad: float
) -> tuple[float, float, float]:
    """World direction of the body z axis for R = Rz(ψ)·Ry(θ)·Rx(φ) (FLU)."""
    sr, cr = math.sin(roll_rad), math.cos(roll_rad)
    sp, cp = math.sin(pitch_rad), math.cos(pitch_rad)
    sy, cy = math.sin(yaw_rad), math.cos(yaw_rad)
    bx, by, bz = cr * sp, -sr, cr * cp
    return cy * bx - sy * by, sy * bx + cy * by, bz


def body_z_axis(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """World direction of the body z axis for R = Rz(ψ)·Ry(θ)·Rx(φ) (FLU)."""
    return np.array(body_z_axis_tuple(roll_rad, pitch_rad, yaw_rad))


@dataclass
class QuadrotorState:
    position_m: np.ndarray
    velocity_mps: np.ndarray
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    thrust: float = 0.0


class PointMassQuadrotor:
    """One emulated airframe; ``step`` advances it by one physics step."""

    def __init__(
        self,
        spec: VehicleSpec,
        state: QuadrotorState,
        realism: RealismSpec = IDEAL,
        *,
        attitude_error: Callable[[float], tuple[float, float, float]] | None = None,
        surface_height: Callable[[float, float, float], float] | None = None,
        surface_top_m: float = math.inf,
    ) -> None:
        """``realism`` sets delay, drift and ground effect (SPEC §5.6).

        ``attitude_error(t)`` is the autopilot's believed − true attitude
        (``emulator.realism.autopilot_estimate``): the attitude loop holds the
        setpoint in its believed frame, so it flies to setpoint − error.
        ``surface_height(x, y, t)`` is the height of what lies below (pad or
        ground), asked only for ground effect and only within four rotor radii
        above ``surface_top_m`` (nothing reaches higher).
        """
        self.spec = spec
        self.state = state
        self.realism = realism
        self.attitude_error = attitude_error
        self.surface_height = surface_height
        self._ground_effect_ceiling_m = surface_top_m + 4.0 * realism.rotor_radius_m
        self.t_s = 0.0
        self._delayed: deque[tuple[float, AttitudeSetpoint]] = deque()
        self._active: AttitudeSetpoint | None = None
        self._flown: tuple[AttitudeSetpoint, tuple[float, ...], AttitudeSetpoint] | None = None
        self._max_tilt_rad = math.radians(spec.max_tilt_deg)
        self._max_tilt_rate_radps = math.radians(spec.max_tilt_rate_dps)
        self._max_yaw_rate_radps = math.radians(spec.max_yaw_rate_dps)

    def _follow(self, current: float, target: float, max_rate: float, dt_s: float) -> float:
        rate = max(-max_rate, min(max_rate, (target - current) / self.spec.attitude_tau_s))
        return current + rate * dt_s

    def hover_thrust_now(self) -> float:
        """The normalised thrust that holds the weight now (it grows as the battery sags)."""
        r = self.realism
        if r.hover_thrust_drift == 0.0:
            return self.spec.hover_thrust
        return self.spec.hover_thrust * (
            1.0 + r.hover_thrust_drift * self.t_s / r.hover_thrust_drift_period_s
        )

    def _delay(self, setpoint: AttitudeSetpoint) -> AttitudeSetpoint:
        """The setpoint the attitude loop acts on now: the newest one at least the delay old."""
        queue = self._delayed
        if self._active is None:  # before the first setpoint arrives: hold what it has
            st = self.state
            self._active = AttitudeSetpoint(
                self.t_s, st.roll_rad, st.pitch_rad, st.yaw_rad, 0.0, st.thrust
            )
        if not queue or queue[-1][1] is not setpoint:
            queue.append((self.t_s, setpoint))
        due = self.t_s - self.realism.attitude_delay_s + 1e-9
        while queue and queue[0][0] <= due:
            self._active = queue.popleft()[1]
        return self._active

    def step(
        self,
        setpoint: AttitudeSetpoint,
        wind_mps: np.ndarray,
        dt_s: float,
        height_above_surface_m: float | None = None,
    ) -> None:
        """Advance by ``dt_s`` under ``setpoint`` in air moving at ``wind_mps`` (3-vector).

        ``height_above_surface_m`` (the pad's or the ground's, whichever is
        below) is needed only for ground effect, and only near a surface.
        """
        s, spec = self.state, self.spec
        if self.realism.attitude_delay_s > 0.0:
            setpoint = self._delay(setpoint)
        if self.attitude_error is not None:
            error = self.attitude_error(self.t_s)
            flown = self._flown
            if flown is None or flown[0] is not setpoint or flown[1] != error:
                flown = self._flown = (setpoint, error, flown_setpoint(setpoint, error))
            setpoint = flown[2]
        if (
            height_above_surface_m is None
            and self.surface_height is not None
            and self.realism.rotor_radius_m > 0.0
            and float(s.position_m[2]) < self._ground_effect_ceiling_m
        ):
            px, py, pz = s.position_m.tolist()
            height_above_surface_m = pz - self.surface_height(px, py, self.t_s)
        roll_sp = max(-self._max_tilt_rad, min(self._max_tilt_rad, setpoint.roll_rad))
        pitch_sp = max(-self._max_tilt_rad, min(self._max_tilt_rad, setpoint.pitch_rad))
        s.roll_rad = self._follow(s.roll_rad, roll_sp, self._max_tilt_rate_radps, dt_s)
        s.pitch_rad = self._follow(s.pitch_rad, pitch_sp, self._max_tilt_rate_radps, dt_s)
        yaw_err = wrap_angle(setpoint.yaw_rad - s.yaw_rad)
        s.yaw_rad = wrap_angle(
            self._follow(0.0, yaw_err, self._max_yaw_rate_radps, dt_s) + s.yaw_rad
        )
        thrust_sp = max(0.0, min(1.0, setpoint.thrust))
        s.thrust += (thrust_sp - s.thrust) * min(1.0, dt_s / spec.thrust_tau_s)

        # Element by element in the same order as the vector form (so the same bits),
        # without building small numpy arrays 200 times a second.
        specific_force = s.thrust / self.hover_thrust_now() * GRAVITY_MPS2
        if height_above_surface_m is not None:
            specific_force *= ground_effect_factor(
                self.realism.rotor_radius_m, height_above_surface_m
            )
        zx, zy, zz = body_z_axis_tuple(s.roll_rad, s.pitch_rad, s.yaw_rad)
        drag = spec.drag_per_s
        vx, vy, vz = s.velocity_mps.tolist()
        wx, wy, wz = wind_mps.tolist()
        ax = specific_force * zx - drag * (vx - wx)
        ay = specific_force * zy - drag * (vy - wy)
        az = (specific_force * zz - GRAVITY_MPS2) - drag * (vz - wz)
        vx, vy, vz = vx + ax * dt_s, vy + ay * dt_s, vz + az * dt_s
        px, py, pz = s.position_m.tolist()
        s.velocity_mps = np.array([vx, vy, vz])
        s.position_m = np.array([px + vx * dt_s, py + vy * dt_s, pz + vz * dt_s])
        self.t_s += dt_s

    def rest_on(self, surface_z_m: float, surface_velocity_mps: np.ndarray) -> None:
        """Sit on a surface (ground or pad): carried with it, motors idle."""
        s = self.state
        s.position_m = np.array([s.position_m[0], s.position_m[1], surface_z_m])
        s.velocity_mps = np.array(surface_velocity_mps, dtype=float)
        s.roll_rad = s.pitch_rad = 0.0
        s.thrust = 0.0

    def telemetry(self, t_s: float, armed: bool = True, landed: bool = False) -> VehicleTelemetry:
        s = self.state
        return VehicleTelemetry(
            t_s=t_s,
            position_m=(float(s.position_m[0]), float(s.position_m[1]), float(s.position_m[2])),
            velocity_mps=(
                float(s.velocity_mps[0]),
                float(s.velocity_mps[1]),
                float(s.velocity_mps[2]),
            ),
            roll_rad=s.roll_rad,
            pitch_rad=s.pitch_rad,
            yaw_rad=s.yaw_rad,
            armed=armed,
            landed=landed,
        )
