"""Reads a scenario's ``[realism]`` table (SPEC §5.6) into a ``RealismSpec``, refusing bad input.

``emulator.scenario_loader`` calls ``parse_realism`` with its table reader
(``emulator.scenario_fields.Table``), so errors name the file and the dotted
key like every other key's. A ``field`` profile may raise any magnitude but
lower none below its SPEC floor: a field figure measured on a kinder world
would not be a field figure.
"""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Any

from emulator.realism.spec import (
    CEILINGS_IN_FIELD,
    FIELD,
    FREE_IN_FIELD,
    MAGNITUDE_FLOORS_IN_FIELD,
    PROFILE_SPECS,
    PROFILES,
    RealismSpec,
)
from emulator.scenario_fields import Range, Table, show

_PROBABILITIES = frozenset({"link_loss"})
_SIGNED = frozenset({"lens_k1", "lens_k2"})
_POSITIVE = frozenset({n for n in (f.name for f in fields(RealismSpec)) if n.endswith("_tau_s")})
_POSITIVE |= {"hover_thrust_drift_period_s", "clutter_range_m"}
_FRACTIONS = frozenset({"calibration_focal_error", "shadow_depth"})


def _bounds(name: str) -> dict[str, Any]:
    """The accepted interval of one key, as ``scenario_fields.Range`` keyword arguments."""
    if name in _SIGNED:
        return {"lo": -1.0, "hi": 1.0}
    if name in _PROBABILITIES:
        return {"lo": 0.0, "hi": 1.0, "hi_open": True}
    if name in _FRACTIONS:
        return {"lo": 0.0, "hi": 1.0, "hi_open": True}
    if name == "sun_elevation_deg":
        return {"lo": 0.0, "hi": 90.0, "lo_open": True}
    if name in _POSITIVE:
        return {"lo": 0.0, "lo_open": True}
    return {"lo": 0.0}


def parse_realism(t: Table) -> RealismSpec:
    """The ``[realism]`` table read through the scenario loader's ``Table`` ``t``."""
    names = [f.name for f in fields(RealismSpec)]
    t.allow_only(names)
    profile = t.choice("profile", "ideal", PROFILES)
    base = PROFILE_SPECS[profile]
    values: dict[str, Any] = {}
    for name in names[1:]:
        default = getattr(base, name)
        if isinstance(default, bool):
            values[name] = t.flag(name, default)
        elif isinstance(default, int):
            values[name] = t.integer(name, default, Range(lo=0))
        else:
            values[name] = t.number(name, default, Range(**_bounds(name)))
    spec = replace(base, **values)
    if profile == "field":
        for name in names[1:]:
            problem = _below_floor(name, getattr(spec, name))
            if problem is not None:
                raise t.error(name, problem, show(t.data[name]))
    return spec


def _below_floor(name: str, value: Any) -> str | None:
    """Why ``value`` is kinder than the field profile allows, or None when it is not."""
    floor = getattr(FIELD, name)
    tail = ' (SPEC §5.6 floor of profile = "field"; start from profile = "ideal" to study less)'
    if name in FREE_IN_FIELD:
        return None
    if name in CEILINGS_IN_FIELD:
        return None if value <= floor else f"a value <= {floor:g}{tail}"
    if name in MAGNITUDE_FLOORS_IN_FIELD:
        return None if abs(value) >= abs(floor) else f"|value| >= {abs(floor):g}{tail}"
    if isinstance(floor, bool):
        return None if value or not floor else f"true{tail}"
    return None if value >= floor else f"a value >= {floor:g}{tail}"
