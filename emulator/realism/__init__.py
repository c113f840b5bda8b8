"""The imperfect world of the field profile (SPEC §5.6): each imperfection a small model.

Emulator-side only: these models stand between the true world and what the
companion is given (its telemetry, its camera frames, the rover's broadcast)
and between the companion's setpoints and the airframe. The companion never
imports this package; it must cope with what comes out of it using only what
a real companion would know (its calibration, its telemetry, the link).

Every model draws from its own child of the scenario's seed
(``seeding.model_rng``), so adding a model changes no other model's draws,
and a field run stays a pure function of the scenario and its seed.
"""

from emulator.realism.loader import parse_realism
from emulator.realism.spec import FIELD, IDEAL, PROFILES, RealismSpec

__all__ = ["FIELD", "IDEAL", "PROFILES", "RealismSpec", "parse_realism"]
