"""The field profile's camera for one UAV, and the calibration its companion holds.

``field_camera`` puts together what ``CameraRenderer`` adds in the field
(``emulator.camera_effects.FieldCamera``): the true lens, the sun, the
clutter, the photographs. ``companion_calibration`` is the camera model the
companion is configured with: the same lens measured imperfectly — focal
length off by ``calibration_focal_error`` (either sign) and the principal
point off by ``calibration_principal_point_px`` in a random direction, with
the distortion coefficients as calibrated. Both are drawn per UAV (each has
its own camera) from named streams of the scenario's seed.
"""

from __future__ import annotations

import math

from companion.estimation.estimator_factory import Calibration
from emulator.camera_effects import FieldCamera
from emulator.camera_lens import LensDistortion
from emulator.camera_model import PinholeCamera
from emulator.realism.clutter import place_clutter
from emulator.realism.seeding import model_rng, model_seed
from emulator.realism.spec import RealismSpec
from emulator.rover_motion import RoverMotion
from emulator.scenario import CameraSpec


def true_lens(spec: RealismSpec, camera: CameraSpec) -> LensDistortion:
    model = PinholeCamera.from_spec(camera)
    return LensDistortion(spec.lens_k1, spec.lens_k2, model.focal_px, model.cx_px, model.cy_px)


def field_camera(
    spec: RealismSpec,
    camera: CameraSpec,
    motion: RoverMotion,
    seed: int,
    index: int,
    max_time_s: float,
) -> FieldCamera:
    """What the field adds to UAV ``index``'s camera (one sun and one scenery for every UAV)."""
    sun = model_rng(seed, "sun")
    return FieldCamera(
        lens=true_lens(spec, camera),
        exposure_time_s=spec.exposure_time_s,
        exposure_step_std=spec.exposure_step_std,
        exposure_step_rate_hz=spec.exposure_step_rate_hz,
        shadow_depth=spec.shadow_depth,
        glare_lobe_deg=spec.glare_lobe_deg,
        sun_elevation_deg=spec.sun_elevation_deg,
        sun_azimuth_rad=float(sun.uniform(-math.pi, math.pi)),
        clutter=place_clutter(spec, motion, seed, max_time_s),
        photo_ground=spec.photo_ground,
        seed_sequence=model_seed(seed, "camera-exposure", index),
    )


def companion_calibration(
    spec: RealismSpec, camera: CameraSpec, seed: int, index: int
) -> Calibration:
    """The calibration UAV ``index``'s companion holds: the true lens, measured with an error."""
    model = PinholeCamera.from_spec(camera)
    rng = model_rng(seed, "camera-calibration", index)
    sign = 1.0 if rng.random() < 0.5 else -1.0
    focal = model.focal_px * (1.0 + sign * spec.calibration_focal_error)
    angle = float(rng.uniform(-math.pi, math.pi))
    offset = spec.calibration_principal_point_px
    return Calibration(
        focal_px=focal,
        principal_px=(
            model.cx_px + offset * math.cos(angle),
            model.cy_px + offset * math.sin(angle),
        ),
        k1=spec.lens_k1,
        k2=spec.lens_k2,
    )
