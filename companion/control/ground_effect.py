"""Ground effect: a rotor near a surface pushes harder (Cheeseman & Bennett 1955).

T_IGE / T_OGE = 1 / (1 − (r / 4z)²) for a rotor of radius r at height z
above a surface. The companion divides its thrust by it in the last
decimetres (it knows its rotor radius and, from the pad's apparent size, its
height above the pad), because 20–30 % of extra lift is more than the
disturbance observer absorbs in time: the UAV floated a few centimetres above
the pad for seconds while the rover drove away (seen in the field profile).
The emulated airframe (``emulator.quadrotor``) uses the same law.
"""

from __future__ import annotations

MIN_HEIGHT_PER_RADIUS = 0.5
"""Below z = r/2 the factor is held at its value there (×4/3): the image-rotor model is
validated down to about half a radius, and below it the formula's pole at z = r/4 is no
physics (the skids touch first)."""


def ground_effect_factor(rotor_radius_m: float, height_m: float) -> float:
    """Thrust in ground effect over thrust out of it: 1 / (1 − (r / 4z)²), z held ≥ r/2."""
    if rotor_radius_m <= 0.0:
        return 1.0
    z = max(height_m, MIN_HEIGHT_PER_RADIUS * rotor_radius_m)
    ratio = rotor_radius_m / (4.0 * z)
    return 1.0 / (1.0 - ratio * ratio)
