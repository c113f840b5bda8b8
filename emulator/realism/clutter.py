"""Red clutter near the rover's path: what a detector of red must not take for the pad.

Three kinds, cycled when more are asked for (SPEC §5.6: a car-, a sign-
and a roof-like object at least), each textured from a real photograph
(``emulator.camera_scenery``) and sized like the real thing:

- a red car seen from above: its roof, 4.4 m × 1.8 m, 1.45 m above the ground;
- a road sign facing the traffic: an octagon 0.75 m across, its centre 2.2 m up;
- a shed with a terracotta roof: 6 m × 4 m, 3 m up.

They stand beside the part of the path the rover drives in the run's first
``CLUTTER_SPAN_S`` (where the UAVs approach and look), at a lateral distance
from 2.5 m (clear of the rover) to ``clutter_range_m``, nearer ones more
likely (the distance is 2.5 m + (range − 2.5 m)·u², u uniform), never over
the path itself. Drawn from the run's ``clutter`` stream, so the scenery is
a pure function of the scenario and its seed.
"""

from __future__ import annotations

import math

import numpy as np

from emulator.camera_scenery import TexturedPlane
from emulator.realism.seeding import model_rng
from emulator.realism.spec import RealismSpec
from emulator.rover_motion import RoverMotion

CLUTTER_SPAN_S = 40.0
MIN_CLEARANCE_M = 2.5
_KINDS = ("car", "sign", "roof")
_TRIES = 20


def _object(kind: str, x: float, y: float, heading: float, yaw: float) -> TexturedPlane:
    c, s = math.cos(yaw), math.sin(yaw)
    if kind == "car":
        return TexturedPlane(
            "car", (x, y, 1.45), (c, s, 0.0), (-s, c, 0.0), (4.4, 1.8), "red-glaze"
        )
    if kind == "roof":
        return TexturedPlane(
            "roof", (x, y, 3.0), (c, s, 0.0), (-s, c, 0.0), (6.0, 4.0), "terracotta"
        )
    # A sign faces the oncoming traffic: its face's normal points back along the path.
    ch, sh = math.cos(heading), math.sin(heading)
    return TexturedPlane(
        "sign", (x, y, 2.2), (sh, -ch, 0.0), (0.0, 0.0, -1.0), (0.75, 0.75), "red-glaze", True
    )


def _half_extent_m(kind: str) -> float:
    return {"car": 2.4, "sign": 0.4, "roof": 3.7}[kind]


def place_clutter(
    spec: RealismSpec, motion: RoverMotion, seed: int, max_time_s: float
) -> tuple[TexturedPlane, ...]:
    """The scenario's clutter objects, in the world frame."""
    if spec.clutter_objects <= 0:
        return ()
    rng = model_rng(seed, "clutter")
    span = min(max_time_s, CLUTTER_SPAN_S)
    track = np.array([motion.state_at(t).position_m[:2] for t in np.linspace(0.0, span, 401)])
    reach = max(spec.clutter_range_m, MIN_CLEARANCE_M)
    objects = []
    for k in range(spec.clutter_objects):
        kind = _KINDS[k % len(_KINDS)]
        clearance = MIN_CLEARANCE_M + _half_extent_m(kind)
        for _ in range(_TRIES):
            t = span * (k + rng.random()) / spec.clutter_objects
            rover = motion.state_at(t)
            side = 1.0 if rng.random() < 0.5 else -1.0
            lateral = MIN_CLEARANCE_M + (reach - MIN_CLEARANCE_M) * rng.random() ** 2
            lateral = max(lateral, clearance)
            h = rover.heading_rad
            x = rover.position_m[0] - side * lateral * math.sin(h)
            y = rover.position_m[1] + side * lateral * math.cos(h)
            if np.hypot(track[:, 0] - x, track[:, 1] - y).min() >= clearance:
                break
        yaw = (
            h + float(rng.normal(0.0, 0.3))
            if kind == "car"
            else float(rng.uniform(-math.pi, math.pi))
        )
        objects.append(_object(kind, x, y, h, yaw))
    return tuple(objects)
