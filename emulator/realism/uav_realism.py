"""Everything the field profile changes for one UAV, built once, for fast mode and hil alike.

The runners stay small: they ask this bundle for the airframe (delay, drift,
ground effect, flying on its believed attitude), the autopilot's estimate
(``AutopilotEstimate`` as ``Px4Autopilot``'s ``estimate``), the camera's
field effects and its delivery queue, and the companion configuration an
integrator would write for this vehicle (its camera calibration, the
camera's nominal latency, the rotor radius). In the ideal profile every
part is the identity, and nothing is drawn.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

from companion.pipeline import PipelineConfig
from emulator.camera_effects import FieldCamera
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.realism.autopilot_estimate import AutopilotEstimate
from emulator.realism.camera_delivery import FrameDelivery
from emulator.realism.camera_field import companion_calibration, field_camera
from emulator.rover_motion import RoverMotion
from emulator.scenario import Scenario


class UavRealism:
    """The field profile's models for UAV ``index`` (its position in ``scenario.uavs``)."""

    def __init__(self, scenario: Scenario, index: int, motion: RoverMotion) -> None:
        self.scenario = scenario
        self.index = index
        spec = scenario.realism
        self.spec = spec
        self.ideal = spec.is_ideal
        self.estimate = AutopilotEstimate(spec, scenario.seed, index)
        self.delivery = FrameDelivery(spec, scenario.seed, index)
        self.field_camera: FieldCamera | None = None
        if not self.ideal:
            self.field_camera = field_camera(
                spec, scenario.camera, motion, scenario.seed, index, scenario.max_time_s
            )

    def airframe(
        self,
        state: QuadrotorState,
        surface_height: Callable[[float, float, float], float] | None = None,
        surface_top_m: float = math.inf,
    ) -> PointMassQuadrotor:
        """The emulated airframe, flying on the autopilot's belief of its attitude.

        ``surface_height(x, y, t)`` (the pad's or the ground's height) gives the
        airframe its ground effect within four rotor radii of ``surface_top_m``.
        """
        error = None if self.estimate.perfect else self.estimate.attitude_error_rad
        return PointMassQuadrotor(
            self.scenario.vehicle,
            state,
            self.spec,
            attitude_error=error,
            surface_height=surface_height,
            surface_top_m=surface_top_m,
        )

    def estimate_fn(self) -> AutopilotEstimate | None:
        """What ``Px4Autopilot(estimate=...)`` takes: None when the estimate is the truth."""
        return None if self.estimate.perfect else self.estimate

    def companion_config(self, config: PipelineConfig) -> PipelineConfig:
        """The companion's configuration as an integrator would write it for this airframe.

        The camera's calibration (as measured: a little off), its nominal
        capture latency and jitter, the rotor radius: what a real companion is
        told, never the truth of one flight.
        """
        if self.ideal:
            return config
        spec, camera = self.spec, self.scenario.camera
        cal = companion_calibration(spec, camera, self.scenario.seed, self.index)
        intrinsics = replace(
            config.vision.camera.intrinsics,
            focal_px=cal.focal_px,
            principal_px=cal.principal_px,
            k1=cal.k1,
            k2=cal.k2,
        )
        vision = replace(
            config.vision,
            camera=replace(config.vision.camera, intrinsics=intrinsics),
            capture_latency_s=spec.camera_latency_s,
            capture_jitter_s=spec.camera_latency_jitter_s,
        )
        controller = replace(config.controller, rotor_radius_m=spec.rotor_radius_m)
        return replace(config, vision=vision, controller=controller)
