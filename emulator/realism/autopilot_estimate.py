"""What the autopilot believes about its own state: EKF2-like errors on the true state.

PX4's EKF2 fuses GNSS, baro, IMU and magnetometer; what it reports is the
truth plus errors of a known character (SPEC §5.6, README "Field realism"):

- horizontal position: white noise (GNSS jitter) plus a Gauss–Markov bias
  (multipath, ionosphere: metres that wander over minutes);
- height: white noise plus a baro drift (weather, temperature, prop wash);
- velocity: white noise plus a small bias (GNSS Doppler is good);
- roll and pitch: a few tenths of a degree (the accelerometer's bias seen
  through the tilt estimate); heading: a few degrees (the magnetometer).

``AutopilotEstimate`` is the ``estimate`` callable of the emulated PX4:
truth in, believed state out, everything the autopilot reports goes through
it. The autopilot also *flies* on its belief: it holds the attitude it
believes it has, so the airframe's true attitude is the setpoint minus the
attitude error (``attitude_error_rad``), which the vehicle model applies.
"""

from __future__ import annotations

import math
from dataclasses import replace

from companion.messages import AttitudeSetpoint, VehicleTelemetry
from emulator.realism.gauss_markov import GaussMarkov, white
from emulator.realism.seeding import model_rng
from emulator.realism.spec import RealismSpec

ATTITUDE_ERROR_STEP_S = 0.02


def _wrap(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


class AutopilotEstimate:
    """Truth → the autopilot's estimate, for one vehicle; deterministic for (seed, index)."""

    def __init__(self, spec: RealismSpec, seed: int, index: int = 0) -> None:
        self.spec = spec
        rng = model_rng(seed, "autopilot-estimate", index)
        self._rng = rng
        self._position_bias = GaussMarkov(spec.position_bias_m, spec.position_bias_tau_s, rng, 2)
        self._height_drift = GaussMarkov(spec.height_drift_m, spec.height_drift_tau_s, rng, 1)
        self._velocity_bias = GaussMarkov(spec.velocity_bias_mps, spec.velocity_bias_tau_s, rng, 3)
        tilt = math.radians(spec.attitude_error_deg)
        self._tilt_error = GaussMarkov(tilt, spec.attitude_error_tau_s, rng, 2)
        heading = math.radians(spec.heading_error_deg)
        self._heading_error = GaussMarkov(heading, spec.attitude_error_tau_s, rng, 1)
        self._last: tuple[VehicleTelemetry, VehicleTelemetry] | None = None
        self._attitude_cache: tuple[float, tuple[float, float, float]] | None = None
        self.perfect = not any(
            (
                spec.position_white_m,
                spec.position_bias_m,
                spec.height_white_m,
                spec.height_drift_m,
                spec.velocity_white_mps,
                spec.velocity_bias_mps,
                spec.attitude_error_deg,
                spec.heading_error_deg,
            )
        )

    def attitude_error_rad(self, t_s: float) -> tuple[float, float, float]:
        """(roll, pitch, yaw) believed − true at ``t_s``, advanced at most every 20 ms.

        The errors wander over a minute: stepping them at every 5 ms physics
        step changed nothing but the cost.
        """
        cached = self._attitude_cache
        if cached is not None and t_s - cached[0] < ATTITUDE_ERROR_STEP_S and t_s >= cached[0]:
            return cached[1]
        roll, pitch = self._tilt_error.at(t_s).tolist()
        error = (roll, pitch, float(self._heading_error.at(t_s)[0]))
        self._attitude_cache = (t_s, error)
        return error

    def __call__(self, truth: VehicleTelemetry) -> VehicleTelemetry:
        """The estimate of ``truth``; the same sample asked twice gets the same answer."""
        if self.perfect:
            return truth
        if self._last is not None and self._last[0] == truth:
            return self._last[1]
        s, t = self.spec, truth.t_s
        bias_xy = self._position_bias.at(t)
        drift_z = float(self._height_drift.at(t)[0])
        noise_xy = white(s.position_white_m, self._rng, 2)
        noise_z = float(white(s.height_white_m, self._rng, 1)[0])
        v_bias = self._velocity_bias.at(t)
        v_noise = white(s.velocity_white_mps, self._rng, 3)
        d_roll, d_pitch, d_yaw = self.attitude_error_rad(t)
        px, py, pz = truth.position_m
        vx, vy, vz = truth.velocity_mps
        estimate = VehicleTelemetry(
            t_s=t,
            position_m=(
                px + float(bias_xy[0] + noise_xy[0]),
                py + float(bias_xy[1] + noise_xy[1]),
                pz + drift_z + noise_z,
            ),
            velocity_mps=(
                vx + float(v_bias[0] + v_noise[0]),
                vy + float(v_bias[1] + v_noise[1]),
                vz + float(v_bias[2] + v_noise[2]),
            ),
            roll_rad=truth.roll_rad + d_roll,
            pitch_rad=truth.pitch_rad + d_pitch,
            yaw_rad=_wrap(truth.yaw_rad + d_yaw),
            armed=truth.armed,
            landed=truth.landed,
            flight_mode=truth.flight_mode,
        )
        self._last = (truth, estimate)
        return estimate


def flown_setpoint(
    setpoint: AttitudeSetpoint, error_rad: tuple[float, float, float]
) -> AttitudeSetpoint:
    """The true attitude the autopilot steers to: it holds the setpoint in its *believed* frame.

    PX4's attitude controller drives its estimate to the setpoint, so the
    airframe ends up at setpoint − (believed − true) on each axis.
    """
    d_roll, d_pitch, d_yaw = error_rad
    return replace(
        setpoint,
        roll_rad=setpoint.roll_rad - d_roll,
        pitch_rad=setpoint.pitch_rad - d_pitch,
        yaw_rad=_wrap(setpoint.yaw_rad - d_yaw),
    )
