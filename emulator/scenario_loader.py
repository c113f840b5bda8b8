"""Turns a scenario file (SPEC §5.1) into the typed objects of ``emulator.scenario``.

Validation happens here, once, at the edge: every unknown key, wrong type and
impossible value is refused with a one-line message naming the file, the dotted
key and what was expected, so the emulator core can trust every field it gets.
"""

from __future__ import annotations

import datetime
import json
import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import MISSING, dataclass, fields, replace
from itertools import pairwise
from pathlib import Path
from typing import Any, TypeVar

from emulator.faults.schedule import FaultSpec
from emulator.realism import parse_realism
from emulator.scenario import (
    CameraSpec,
    DisturbanceSpec,
    LandingPolicySpec,
    PathSpec,
    RoverSpec,
    Scenario,
    SimSpec,
    SinePath,
    StaircasePath,
    StraightPath,
    UavSpec,
    Vec2,
    VehicleSpec,
    WaypointPath,
)
from rover_link.codec import MAX_QUEUE_IDS, MAX_UAV_ID
from rover_link.config_table import read_bounded
from rover_link.landing_policy import LANDING_POLICIES

FILE_KEY = "<file>"
"""The key of an error about the file as a whole (missing, unreadable, not TOML)."""

ESTIMATORS = ("vision", "cooperative", "truth")

_REQUIRED: Any = object()
"""Default marking a key that must be present."""

_T = TypeVar("_T")


class ScenarioError(ValueError):
    """A scenario refused at the edge; the CLI prints ``str()`` and exits with status 2.

    ``path`` is the file (or the ``source`` given to ``parse_scenario``), ``key``
    the dotted key ("rover.path.amplitude_m", "uav[1].offset_m", or ``FILE_KEY``),
    ``expected`` what would have been accepted and ``got`` what was found.
    """

    def __init__(self, path: str, key: str, expected: str, got: str | None = None) -> None:
        self.path = path
        self.key = key
        self.expected = expected
        self.got = got
        super().__init__(_one_line(path, key, expected, got))

    def __reduce__(self) -> tuple[type[ScenarioError], tuple[str, str, str, str | None]]:
        # Campaign workers send errors across processes; keep the fields intact.
        return type(self), (self.path, self.key, self.expected, self.got)


def _one_line(path: str, key: str, expected: str, got: str | None) -> str:
    where = [path] if key in ("", FILE_KEY) else [path, f"key '{key}'"]
    tail = f"expected {expected}" if got is None else f"expected {expected}, got {got}"
    return ": ".join([*where, tail])


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; any problem becomes a ``ScenarioError``."""
    source = str(path)
    try:
        text = read_bounded(path).decode("utf-8")
    except FileNotFoundError:
        raise ScenarioError(source, FILE_KEY, "an existing scenario file", "no such file") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(source, FILE_KEY, "a UTF-8 text file", str(exc)) from None
    except OSError as exc:
        raise ScenarioError(source, FILE_KEY, "a readable file", exc.strerror or str(exc)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, FILE_KEY, "valid TOML", str(exc)) from None
    except RecursionError:
        raise ScenarioError(source, FILE_KEY, "valid TOML", "arrays nested too deeply") from None
    return parse_scenario(data, source)


def parse_scenario(data: Mapping[str, Any], source: str) -> Scenario:
    """Validate already-parsed TOML (campaigns edit the dict before this), naming ``source``."""
    top = _Table(data, "", source)
    top.allow_only(_TOP_KEYS)
    # In file order, so the first problem named is the first a reader meets.
    name = top.text("name", _REQUIRED, non_empty=True)
    seed = top.integer("seed", 0, _Range(0, 2**63 - 1))
    max_time_s = top.number("max_time_s", 120.0, _Range(0.0, MAX_TIME_S, lo_open=True))
    estimator = top.choice("estimator", "vision", ESTIMATORS)
    rover = _rover(top.table("rover", required=True))
    uavs = _uavs(top)
    scenario = Scenario(
        name=name,
        seed=seed,
        max_time_s=max_time_s,
        estimator=estimator,
        rover=rover,
        uavs=uavs,
        landing=_flat(LandingPolicySpec, top.table("landing"), _LANDING),
        camera=_flat(CameraSpec, top.table("camera"), _CAMERA),
        disturbance=_flat(DisturbanceSpec, top.table("disturbance"), _DISTURBANCE),
        vehicle=_flat(VehicleSpec, top.table("vehicle"), _VEHICLE),
        sim=_sim(top.table("sim")),
        realism=parse_realism(top.table("realism")),
        faults=_faults(top.table("faults"), uavs),
        description=top.text("description", ""),
        source_path=source,
    )
    _check_travel(top, scenario)
    return scenario


def _check_travel(top: _Table, scenario: Scenario) -> None:
    """The rover must stay where the link's DBC can say it is, for the whole run."""
    rover = scenario.rover
    fastest = rover.speed_mps or 0.0
    if rover.speed_profile is not None:
        fastest = max(v for _, v in rover.speed_profile)
    if fastest * scenario.max_time_s > MAX_TRAVEL_M:
        expected = (
            f"a run the rover link can follow: speed x max_time_s <= {MAX_TRAVEL_M:g} m "
            f"(the DBC's position range), here {fastest:g} m/s x {scenario.max_time_s:g} s"
        )
        raise top.error("max_time_s", expected, f"{scenario.max_time_s:g}")


_TOP_KEYS = (
    "name",
    "seed",
    "max_time_s",
    "estimator",
    "description",
    "rover",
    "landing",
    "uav",
    "camera",
    "disturbance",
    "vehicle",
    "sim",
    "realism",
    "faults",
)


# --- values -----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Range:
    """An interval of accepted numbers that can also say itself in the error message."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False

    def __contains__(self, x: float) -> bool:
        if not math.isfinite(x):
            return False
        above = x > self.lo if self.lo_open else x >= self.lo
        below = x < self.hi if self.hi_open else x <= self.hi
        return above and below

    def describe(self, noun: str) -> str:
        has_lo, has_hi = math.isfinite(self.lo), math.isfinite(self.hi)
        if has_lo and has_hi:
            left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
            return f"{noun} in {left}{self.lo:g}, {self.hi:g}{right}"
        if has_lo:
            return f"{noun} {'>' if self.lo_open else '>='} {self.lo:g}"
        if has_hi:
            return f"{noun} {'<' if self.hi_open else '<='} {self.hi:g}"
        return noun


_ANY = _Range()
_AT_LEAST_0 = _Range(lo=0.0)
_ABOVE_0 = _Range(lo=0.0, lo_open=True)

# Bounds that keep a run safe to score and finite in time and memory (issue 13), several
# from the rover link's DBC (a value the wire cannot carry would fail deep in a run):
MAX_TIME_S = 3600.0
MIN_PHYSICS_DT_S = 1e-4
MAX_CAMERA_PX = 4096
MAX_WAYPOINTS = 1000
MAX_SPEED_KNOTS = 10_000
MAX_UAVS = MAX_QUEUE_IDS
"""The rover's LandingQueue frame holds six ids."""
MAX_ROVER_SPEED_MPS = 40.0
"""Within the DBC's velocity signal (±65.5 m/s) with room for the path's turns; above the
DART pickup's 110 km/h (30.6 m/s, issue 15.2)."""
MAX_TRAVEL_M = 80_000.0
"""The DBC's position signal spans ±83.8 km: speed × max_time_s must stay inside it."""
_WORLD = _Range(-MAX_TRAVEL_M / 2, MAX_TRAVEL_M / 2)
_HORIZONTAL = _Range(-1000.0, 1000.0)
_HEIGHT = _Range(0.0, 500.0)
_ROVER_SPEED = _Range(0.0, MAX_ROVER_SPEED_MPS)

_TYPE_NAMES: dict[type, str] = {
    bool: "a boolean",
    str: "a string",
    list: "an array",
    datetime.datetime: "a date-time",
    datetime.date: "a date",
    datetime.time: "a time",
}


def _show(value: Any) -> str:
    """Quote what the file held, briefly, so the user can find it."""
    if isinstance(value, Mapping):
        return "a table"
    text = json.dumps(value, default=str)
    if len(text) > 60:
        text = text[:57] + "..."
    kind = _TYPE_NAMES.get(type(value))
    return f"{text} ({kind})" if kind else text


def _as_number(value: Any, key: str, source: str, rng: _Range) -> float:
    """Ints count as floats (TOML writes ``2`` for 2.0); booleans do not."""
    if isinstance(value, bool) or not isinstance(value, int | float) or float(value) not in rng:
        raise ScenarioError(source, key, rng.describe("a number"), _show(value))
    return float(value)


def _as_integer(value: Any, key: str, source: str, rng: _Range) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value not in rng:
        raise ScenarioError(source, key, rng.describe("an integer"), _show(value))
    return value


def _as_numbers(
    value: Any, key: str, source: str, ranges: Sequence[_Range], min_count: int = 0
) -> tuple[float, ...]:
    """An array of numbers; a fixed length when ``ranges`` lists one range per element."""
    fixed = len(ranges) > 1
    expected = _numbers_expected(ranges, min_count)
    if (
        not isinstance(value, list)
        or len(value) < min_count
        or (fixed and len(value) != len(ranges))
    ):
        raise ScenarioError(source, key, expected, _show(value))
    per_item = ranges if fixed else [ranges[0]] * len(value)
    return tuple(
        _as_number(v, f"{key}[{i}]", source, r)
        for i, (v, r) in enumerate(zip(value, per_item, strict=True))
    )


def _numbers_expected(ranges: Sequence[_Range], min_count: int) -> str:
    if len(ranges) > 1:
        return f"an array of {len(ranges)} numbers"
    return f"an array of at least {min_count} number{'' if min_count == 1 else 's'}"


def _pairs_expected(min_count: int) -> str:
    return f"an array of at least {min_count} [a, b] pair{'' if min_count == 1 else 's'}"


def _as_pairs(value: Any, key: str, source: str, min_count: int) -> tuple[Vec2, ...]:
    """An array of ``[a, b]`` number pairs: path points, speed-profile knots."""
    if not isinstance(value, list) or len(value) < min_count:
        raise ScenarioError(source, key, _pairs_expected(min_count), _show(value))
    pairs = (_as_numbers(v, f"{key}[{i}]", source, (_ANY, _ANY)) for i, v in enumerate(value))
    return tuple((a, b) for a, b in pairs)


# --- tables -----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Table:
    """One TOML table and its dotted place in the file, so every error can name the key."""

    data: Mapping[str, Any]
    where: str
    source: str

    def key(self, name: str) -> str:
        return f"{self.where}.{name}" if self.where else name

    def error(self, name: str, expected: str, got: str | None) -> ScenarioError:
        return ScenarioError(self.source, self.key(name), expected, got)

    def allow_only(self, allowed: Sequence[str]) -> None:
        for name in self.data:
            if name not in allowed:
                raise self.error(name, f"one of the keys {', '.join(allowed)}", "an unknown key")

    def _absent(self, name: str, default: Any, expected: str) -> Any:
        if default is _REQUIRED:
            raise self.error(name, expected, "nothing (the key is required)")
        return default

    def table(self, name: str, *, required: bool = False, expected: str = "a table") -> _Table:
        if name not in self.data:
            # An absent optional table reads as empty, so every key takes its default.
            return _Table(
                self._absent(name, _REQUIRED if required else {}, expected),
                self.key(name),
                self.source,
            )
        value = self.data[name]
        if not isinstance(value, Mapping):
            raise self.error(name, expected, _show(value))
        return _Table(value, self.key(name), self.source)

    def number(self, name: str, default: Any, rng: _Range = _ANY) -> Any:
        if name not in self.data:
            return self._absent(name, default, rng.describe("a number"))
        return _as_number(self.data[name], self.key(name), self.source, rng)

    def integer(self, name: str, default: Any, rng: _Range = _ANY) -> Any:
        if name not in self.data:
            return self._absent(name, default, rng.describe("an integer"))
        return _as_integer(self.data[name], self.key(name), self.source, rng)

    def numbers(self, name: str, default: Any, ranges: Sequence[_Range], min_count: int = 0) -> Any:
        if name not in self.data:
            return self._absent(name, default, _numbers_expected(ranges, min_count))
        return _as_numbers(self.data[name], self.key(name), self.source, ranges, min_count)

    def pairs(self, name: str, default: Any, min_count: int) -> Any:
        if name not in self.data:
            return self._absent(name, default, _pairs_expected(min_count))
        return _as_pairs(self.data[name], self.key(name), self.source, min_count)

    def text(self, name: str, default: Any, *, non_empty: bool = False) -> Any:
        expected = "a non-empty string" if non_empty else "a string"
        if name not in self.data:
            return self._absent(name, default, expected)
        value = self.data[name]
        if not isinstance(value, str) or (non_empty and not value.strip()):
            raise self.error(name, expected, _show(value))
        return value

    def choice(self, name: str, default: Any, options: Sequence[str]) -> Any:
        expected = "one of " + ", ".join(f'"{o}"' for o in options)
        if name not in self.data:
            return self._absent(name, default, expected)
        value = self.data[name]
        if not isinstance(value, str) or value not in options:
            raise self.error(name, expected, _show(value))
        return value

    def flag(self, name: str, default: Any) -> Any:
        if name not in self.data:
            return self._absent(name, default, "true or false")
        value = self.data[name]
        if not isinstance(value, bool):
            raise self.error(name, "true or false", _show(value))
        return value


def _bounded_count(t: _Table, name: str, values: Any, most: int, each: _Range | None = None) -> Any:
    """``values`` (a tuple, or a default) with at most ``most`` entries, pairs within ``each``."""
    if isinstance(values, tuple) and len(values) > most:
        raise t.error(name, f"at most {most} entries", f"{len(values)}")
    if each is not None and isinstance(values, tuple):
        for i, pair in enumerate(values):
            if any(v not in each for v in pair):
                raise t.error(f"{name}[{i}]", each.describe("coordinates"), _show(list(pair)))
    return values


_Reader = Callable[[_Table, str, Any], Any]
"""Reads one key of a table given its default (or ``_REQUIRED``)."""


def _num(rng: _Range = _ANY) -> _Reader:
    return lambda t, name, default: t.number(name, default, rng)


def _int(rng: _Range = _ANY) -> _Reader:
    return lambda t, name, default: t.integer(name, default, rng)


def _vec(*ranges: _Range) -> _Reader:
    return lambda t, name, default: t.numbers(name, default, ranges)


def _nonzero_num(t: _Table, name: str, default: Any) -> Any:
    value = t.number(name, default)
    if value == 0.0:
        raise t.error(name, "a non-zero number", _show(t.data[name]))
    return value


def _flat(cls: type[_T], t: _Table, readers: Mapping[str, _Reader], also: Sequence[str] = ()) -> _T:
    """Build a dataclass whose every field is one key; the dataclass fixes keys and defaults.

    ``also`` names keys already consumed by the caller (the path's ``kind``).
    """
    names = [f.name for f in fields(cls)]
    t.allow_only([*also, *names])
    values = {f.name: readers[f.name](t, f.name, _default_of(f)) for f in fields(cls)}
    return cls(**values)


def _default_of(f: Any) -> Any:
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    return _REQUIRED


_LANDING: dict[str, _Reader] = {
    "policy": lambda t, name, default: t.choice(name, default, LANDING_POLICIES),
    "max_yaw_rate_dps": _num(_Range(0.0, 360.0)),
    "max_accel_mps2": _num(_Range(0.0, 50.0)),
    "settle_s": _num(_Range(0.0, 600.0)),
    "headings_deg": lambda t, name, default: _bounded_count(
        t, name, t.numbers(name, default, (_Range(-360.0, 360.0),), min_count=1), 36
    ),
    "heading_tolerance_deg": _num(_Range(0.0, 180.0, lo_open=True)),
    "min_window_s": _num(_Range(0.0, 600.0)),
    "straight_max_lateral_mps2": _num(_Range(0.0, 50.0, lo_open=True)),
    "straight_max_yaw_rate_dps": _num(_Range(0.0, 360.0, lo_open=True)),
}

_CAMERA: dict[str, _Reader] = {
    "width_px": _int(_Range(16, MAX_CAMERA_PX)),
    "height_px": _int(_Range(16, MAX_CAMERA_PX)),
    "hfov_deg": _num(_Range(1.0, 179.0, lo_open=True, hi_open=True)),
    "tilt_deg": _num(_Range(0.0, 90.0)),
    "rate_hz": _num(_Range(0.0, 240.0, lo_open=True)),
}

_DISTURBANCE: dict[str, _Reader] = {
    "pixel_noise_px": _num(_Range(0.0, 100.0)),
    "frame_dropout": _num(_Range(0.0, 1.0, hi_open=True)),
    "wind_mps": _vec(_Range(-50.0, 50.0), _Range(-50.0, 50.0)),
    "gust_std_mps": _num(_Range(0.0, 20.0)),
    "gust_tau_s": _num(_Range(0.01, 1e4)),
}

_VEHICLE: dict[str, _Reader] = {
    "mass_kg": _num(_Range(0.05, 100.0)),
    "hover_thrust": _num(_Range(0.0, 1.0, lo_open=True, hi_open=True)),
    "attitude_tau_s": _num(_Range(0.005, 5.0)),
    "thrust_tau_s": _num(_Range(0.005, 5.0)),
    "max_tilt_deg": _num(_Range(0.0, 89.0, lo_open=True)),
    "max_tilt_rate_dps": _num(_Range(0.0, 3600.0, lo_open=True)),
    "max_yaw_rate_dps": _num(_Range(0.0, 3600.0, lo_open=True)),
    "drag_per_s": _num(_Range(0.0, 10.0)),
    "max_touchdown_speed_mps": _num(_Range(0.0, 20.0, lo_open=True)),
}

_SIM: dict[str, _Reader] = {
    "physics_dt_s": _num(_Range(MIN_PHYSICS_DT_S, 0.05)),
    "control_rate_hz": _num(_Range(1.0, 1000.0)),
}

_UAV: dict[str, _Reader] = {
    "id": _int(_Range(1, MAX_UAV_ID)),
    "offset_m": _vec(_HORIZONTAL, _HORIZONTAL, _HEIGHT),
    "goal_m": _vec(_WORLD, _WORLD, _HEIGHT),
}


_TIME = _num(_AT_LEAST_0)
_DURATION = _num(_ABOVE_0)
_FAULTS: dict[str, _Reader] = {
    "camera_freeze_at_s": _TIME,
    "camera_stop_at_s": _TIME,
    "camera_resume_at_s": _TIME,
    "link_loss": _num(_Range(0.0, 1.0, hi_open=True)),
    "link_latency_s": _num(_Range(0.0, 5.0)),
    "link_silent_at_s": _TIME,
    "link_silent_for_s": _DURATION,
    "telemetry_loss_at_s": _TIME,
    "telemetry_loss_for_s": _DURATION,
    "pilot_takeover_at_s": _TIME,
    "offboard_refused": lambda t, name, default: t.flag(name, default),
    "arming_refused": lambda t, name, default: t.flag(name, default),
    "rover_unsafe_at_s": _TIME,
    "rover_unsafe_for_s": _DURATION,
    "rover_restart_at_s": _TIME,
    "companion_restart_at_s": _TIME,
    "replay_attack_at_s": _TIME,
    "forge_as_rover_at_s": _TIME,
    "uav": lambda t, name, default: t.numbers(name, default, (_Range(lo=1),), min_count=1),
}


# --- sections with rules across keys ------------------------------------------------------


def _faults(t: _Table, uavs: tuple[UavSpec, ...]) -> FaultSpec:
    """SPEC §5.5; ``uav`` must name UAVs of this scenario, a resume must follow its fault."""
    spec = _flat(FaultSpec, t, _FAULTS)
    ids = [u.id for u in uavs]
    if spec.uav is not None:
        for i, value in enumerate(spec.uav):
            if value != int(value) or int(value) not in ids:
                raise t.error(
                    f"uav[{i}]", f"the id of a [[uav]] of this scenario ({ids})", f"{value:g}"
                )
        spec = replace(spec, uav=tuple(int(v) for v in spec.uav))
    resume = spec.camera_resume_at_s
    if resume is not None:
        starts = [s for s in (spec.camera_freeze_at_s, spec.camera_stop_at_s) if s is not None]
        if not starts or resume <= min(starts):
            raise t.error(
                "camera_resume_at_s",
                "a time after camera_freeze_at_s or camera_stop_at_s",
                f"{resume:g}",
            )
    for what in ("link_silent", "telemetry_loss", "rover_unsafe"):
        if getattr(spec, f"{what}_for_s") is not None and getattr(spec, f"{what}_at_s") is None:
            raise t.error(f"{what}_for_s", f"{what}_at_s to be given as well", "no start time")
    return spec


def _sim(t: _Table) -> SimSpec:
    """The companion cannot run more often than the physics steps."""
    sim = _flat(SimSpec, t, _SIM)
    if sim.control_rate_hz * sim.physics_dt_s > 1.0 + 1e-9:
        limit = f"a rate <= 1 / sim.physics_dt_s = {1.0 / sim.physics_dt_s:g} Hz"
        raise t.error("control_rate_hz", limit, f"{sim.control_rate_hz:g}")
    return sim


def _uavs(top: _Table) -> tuple[UavSpec, ...]:
    expected = "one or more [[uav]] tables"
    raw = top.data.get("uav")
    if raw is None:
        raise top.error("uav", expected, "nothing (the key is required)")
    if not isinstance(raw, list) or not raw or not all(isinstance(u, Mapping) for u in raw):
        raise top.error("uav", expected, _show(raw))
    if len(raw) > MAX_UAVS:
        expected = f"at most {MAX_UAVS} [[uav]] tables (the rover's landing queue holds {MAX_UAVS})"
        raise top.error("uav", expected, f"{len(raw)}")
    uavs = tuple(
        _flat(UavSpec, _Table(u, f"uav[{i}]", top.source), _UAV) for i, u in enumerate(raw)
    )
    for i, uav in enumerate(uavs):
        earlier = [u.id for u in uavs[:i]]
        if uav.id in earlier:
            raise top.error(
                f"uav[{i}].id", f"an id no other UAV has (taken: {earlier})", str(uav.id)
            )
    return uavs


def _rover(t: _Table) -> RoverSpec:
    t.allow_only([f.name for f in fields(RoverSpec)])
    defaults = {f.name: _default_of(f) for f in fields(RoverSpec)}
    speed_mps, speed_profile = _rover_speed(t, defaults["speed_mps"])
    pad_size_m = t.number("pad_size_m", defaults["pad_size_m"], _Range(0.1, 10.0))
    body = t.numbers("body_size_m", None, (_ABOVE_0, _ABOVE_0))
    if body is None:
        length, width = defaults["body_size_m"]
        body = (max(length, pad_size_m), max(width, pad_size_m))
    elif min(body) < pad_size_m:
        raise t.error(
            "body_size_m", f"[length, width] each >= pad_size_m = {pad_size_m:g}", _show(list(body))
        )
    return RoverSpec(
        path=_path(t.table("path", required=True, expected=_PATH_EXPECTED)),
        speed_mps=speed_mps,
        speed_profile=speed_profile,
        pad_height_m=t.number("pad_height_m", defaults["pad_height_m"], _Range(0.0, 5.0)),
        pad_size_m=pad_size_m,
        body_size_m=(body[0], body[1]),
    )


def _rover_speed(t: _Table, default_mps: float) -> tuple[float | None, tuple[Vec2, ...] | None]:
    """Exactly one of a constant speed and a profile, so the rover's motion is never ambiguous."""
    if "speed_mps" in t.data and "speed_profile" in t.data:
        raise t.error(
            "speed_profile", "either rover.speed_mps or rover.speed_profile, not both", "both"
        )
    if "speed_profile" not in t.data:
        return t.number("speed_mps", default_mps, _ROVER_SPEED), None
    profile = t.pairs("speed_profile", _REQUIRED, min_count=1)
    _bounded_count(t, "speed_profile", profile, MAX_SPEED_KNOTS)
    for i, (time_s, speed) in enumerate(profile):
        key = f"speed_profile[{i}]"
        if speed not in _ROVER_SPEED or time_s not in _Range(0.0, MAX_TIME_S):
            expected = (
                f"[t_s, v_mps] with t_s in [0, {MAX_TIME_S:g}], {_ROVER_SPEED.describe('v_mps')}"
            )
            raise t.error(key, expected, _show(list(profile[i])))
        if i > 0 and time_s <= profile[i - 1][0]:
            expected = f"[t_s, v_mps] with t_s > {profile[i - 1][0]:g} (times strictly increase)"
            raise t.error(key, expected, _show(list(profile[i])))
    return None, profile


_PATH_EXPECTED = 'an inline table such as { kind = "straight", heading_deg = 0 }'
_PATH_KINDS: dict[str, type] = {
    "straight": StraightPath,
    "waypoints": WaypointPath,
    "sine": SinePath,
    "staircase": StaircasePath,
}

_PATH_READERS: dict[str, _Reader] = {
    "heading_deg": _num(_Range(-360.0, 360.0)),
    "points": lambda t, name, default: _bounded_count(
        t, name, t.pairs(name, default, min_count=2), MAX_WAYPOINTS, _WORLD
    ),
    "loop": lambda t, name, default: t.flag(name, default),
    # A sharp corner (radius 0) needs an infinite yaw rate: the rover's motion refuses it.
    "corner_radius_m": _num(_Range(0.0, 1e4, lo_open=True)),
    "amplitude_m": _num(_Range(0.0, 1e3)),
    "wavelength_m": _num(_Range(1.0, 1e5)),
    "step_length_m": _num(_Range(0.5, 1e4)),
    "step_width_m": _nonzero_num,
}


def _path(t: _Table) -> PathSpec:
    kind = t.choice("kind", _REQUIRED, tuple(_PATH_KINDS))
    path = _flat(_PATH_KINDS[kind], t, _PATH_READERS, also=("kind",))
    if isinstance(path, WaypointPath):
        _check_waypoints(t, path)
    if isinstance(path, StaircasePath):
        _check_staircase(t, path)
    return path


def _check_waypoints(t: _Table, path: WaypointPath) -> None:
    """Zero-length legs have no heading, and corner arcs must fit on the legs they join."""
    points = path.points
    for i in range(1, len(points)):
        if points[i] == points[i - 1]:
            raise t.error(
                f"points[{i}]", "a point different from the one before", _show(list(points[i]))
            )
    if path.loop and points[-1] == points[0]:
        expected = "a last point different from the first (loop = true closes the path itself)"
        raise t.error(f"points[{len(points) - 1}]", expected, _show(list(points[-1])))
    _check_corners_fit(t, points, path.loop, path.corner_radius_m)


def _check_corners_fit(t: _Table, points: Sequence[Vec2], loop: bool, radius_m: float) -> None:
    n = len(points)
    corners = range(n) if loop else range(1, n - 1)
    turns = {i: _turn_rad(points, i) for i in corners}
    for i, turn in turns.items():
        if radius_m > 0.0 and turn > math.pi - 1e-6:
            expected = "a point where the path does not double back (no arc rounds a U-turn)"
            raise t.error(f"points[{i}]", expected, _show(list(points[i])))
    cut = [radius_m * math.tan(turns.get(i, 0.0) / 2.0) for i in range(n)]
    legs = pairwise([*range(n), 0] if loop else range(n))
    for i, j in legs:
        length, need = math.dist(points[i], points[j]), cut[i] + cut[j]
        if need > length * (1.0 + 1e-9):
            expected = (
                f"a radius whose arcs fit on every leg (points[{i}] to points[{j}] is "
                f"{length:.3g} m long, its arcs need {need:.3g} m)"
            )
            raise t.error("corner_radius_m", expected, f"{radius_m:g}")


def _turn_rad(points: Sequence[Vec2], i: int) -> float:
    """The heading change at point i; its arc starts r·tan(turn/2) before and after it."""
    (ax, ay), (bx, by), (cx, cy) = points[i - 1], points[i], points[(i + 1) % len(points)]
    ux, uy, vx, vy = bx - ax, by - ay, cx - bx, cy - by
    return abs(math.atan2(ux * vy - uy * vx, ux * vx + uy * vy))


def _check_staircase(t: _Table, path: StaircasePath) -> None:
    """Every step is a leg with a 90° arc at each end, so it must be at least 2·r long."""
    shortest = min(path.step_length_m, abs(path.step_width_m))
    if 2.0 * path.corner_radius_m > shortest * (1.0 + 1e-9):
        expected = f"a radius <= half the shorter step ({shortest / 2.0:g} m)"
        raise t.error("corner_radius_m", expected, f"{path.corner_radius_m:g}")
