"""What the rover broadcasts about itself: its own GNSS/INS estimate, in its own local frame.

The rover's navigation is a GNSS receiver and an IMU like the UAV's, and
its local frame is its own: its origin is where *it* was switched on, and
its axes are turned by its own heading reference, so the rover's (x, y) are
not the UAV's. Here the rover's frame sits ``rover_origin_offset_m`` from
the UAV's origin (in a direction drawn per seed) and is turned by
``rover_origin_rotation_deg`` (sign drawn per seed); on top come white
noise on position, velocity, acceleration, heading and yaw rate and a
Gauss–Markov bias on position. The rover's own landing policy runs on this
same estimate, as it would on the vehicle.
"""

from __future__ import annotations

import math

from emulator.realism.gauss_markov import GaussMarkov, white
from emulator.realism.seeding import model_rng
from emulator.realism.spec import RealismSpec
from rover_link.messages import RoverState


def _wrap(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


class RoverBroadcast:
    """True rover state (UAV world frame) → the state the rover broadcasts (its frame, noisy)."""

    def __init__(self, spec: RealismSpec, seed: int) -> None:
        self.spec = spec
        rng = model_rng(seed, "rover-broadcast")
        self._rng = rng
        bearing = float(rng.uniform(-math.pi, math.pi))
        sign = 1.0 if rng.random() < 0.5 else -1.0
        self.origin_m = (
            spec.rover_origin_offset_m * math.cos(bearing),
            spec.rover_origin_offset_m * math.sin(bearing),
        )
        self.rotation_rad = sign * math.radians(spec.rover_origin_rotation_deg)
        self._bias = GaussMarkov(spec.rover_position_bias_m, spec.rover_position_bias_tau_s, rng, 2)
        self._last: tuple[RoverState, RoverState] | None = None
        self.perfect = not any(
            (
                spec.rover_position_white_m,
                spec.rover_position_bias_m,
                spec.rover_velocity_white_mps,
                spec.rover_acceleration_white_mps2,
                spec.rover_heading_white_deg,
                spec.rover_yaw_rate_white_dps,
                spec.rover_origin_offset_m,
                spec.rover_origin_rotation_deg,
            )
        )

    def to_rover_frame(self, x: float, y: float) -> tuple[float, float]:
        """A world-frame vector (not a point) in the rover's axes."""
        c, s = math.cos(self.rotation_rad), math.sin(self.rotation_rad)
        return c * x + s * y, -s * x + c * y

    def __call__(self, truth: RoverState) -> RoverState:
        """The broadcast of ``truth``; the same state asked twice gets the same answer."""
        if self.perfect:
            return truth
        if self._last is not None and self._last[0] == truth:
            return self._last[1]
        s = self.spec
        px, py = self.to_rover_frame(
            truth.position_m[0] - self.origin_m[0], truth.position_m[1] - self.origin_m[1]
        )
        vx, vy = self.to_rover_frame(truth.velocity_mps[0], truth.velocity_mps[1])
        ax, ay = self.to_rover_frame(truth.acceleration_mps2[0], truth.acceleration_mps2[1])
        bias = self._bias.at(truth.t_s)
        p_noise = white(s.rover_position_white_m, self._rng, 2)
        v_noise = white(s.rover_velocity_white_mps, self._rng, 3)
        a_noise = white(s.rover_acceleration_white_mps2, self._rng, 3)
        heading_noise = float(white(math.radians(s.rover_heading_white_deg), self._rng)[0])
        rate_noise = float(white(math.radians(s.rover_yaw_rate_white_dps), self._rng)[0])
        broadcast = RoverState(
            t_s=truth.t_s,
            position_m=(
                px + float(bias[0] + p_noise[0]),
                py + float(bias[1] + p_noise[1]),
                truth.position_m[2],
            ),
            velocity_mps=(
                vx + float(v_noise[0]),
                vy + float(v_noise[1]),
                truth.velocity_mps[2] + float(v_noise[2]),
            ),
            acceleration_mps2=(
                ax + float(a_noise[0]),
                ay + float(a_noise[1]),
                truth.acceleration_mps2[2] + float(a_noise[2]),
            ),
            heading_rad=_wrap(truth.heading_rad - self.rotation_rad + heading_noise),
            yaw_rate_radps=truth.yaw_rate_radps + rate_noise,
        )
        self._last = (truth, broadcast)
        return broadcast
