"""Point-mass quadrotor flown the way PX4's attitude loop would fly it.

The companion streams attitude + normalised thrust setpoints; PX4 tracks the
attitude with a fast inner loop and the motors deliver the thrust. We model
that as: attitude following its setpoint with a first-order lag, limited in
tilt and in rate; thrust through a first-order motor lag and mapped to force
through the hover-thrust value (thrust = hover_thrust holds the weight); then
a point mass with linear drag against the air (so wind pushes it). Frames:
world z up, body FLU (see ``companion.messages``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.messages import AttitudeSetpoint, VehicleTelemetry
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

    def __init__(self, spec: VehicleSpec, state: QuadrotorState) -> None:
        self.spec = spec
        self.state = state
        self._max_tilt_rad = math.radians(spec.max_tilt_deg)
        self._max_tilt_rate_radps = math.radians(spec.max_tilt_rate_dps)
        self._max_yaw_rate_radps = math.radians(spec.max_yaw_rate_dps)

    def _follow(self, current: float, target: float, max_rate: float, dt_s: float) -> float:
        rate = max(-max_rate, min(max_rate, (target - current) / self.spec.attitude_tau_s))
        return current + rate * dt_s

    def step(self, setpoint: AttitudeSetpoint, wind_mps: np.ndarray, dt_s: float) -> None:
        """Advance by ``dt_s`` under ``setpoint`` in air moving at ``wind_mps`` (3-vector)."""
        s, spec = self.state, self.spec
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
        specific_force = s.thrust / spec.hover_thrust * GRAVITY_MPS2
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
