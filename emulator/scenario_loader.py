"""Turns a scenario file (SPEC §5.1) into the typed objects of ``emulator.scenario``.

Validation happens here, once, at the edge: every unknown key, wrong type and
impossible value is refused with a one-line message naming the file, the dotted
key and what was expected, so the emulator core can trust every field it gets.
This module holds the scenario's schema (its keys, their bounds, the rules
across keys); ``emulator.scenario_fields`` the table reading every key goes
through.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import fields, replace
from itertools import pairwise
from pathlib import Path
from typing import Any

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
from emulator.scenario_fields import (
    ABOVE_0,
    AT_LEAST_0,
    FILE_KEY,
    REQUIRED,
    Range,
    Reader,
    ScenarioError,
    Table,
    bounded_count,
    default_of,
    flat,
    integer,
    nonzero_num,
    num,
    show,
    vec,
)
from rover_link.codec import MAX_QUEUE_IDS, MAX_UAV_ID
from rover_link.config_table import read_bounded
from rover_link.landing_policy import LANDING_POLICIES

ESTIMATORS = ("vision", "cooperative", "truth")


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
    top = Table(data, "", source)
    top.allow_only(_TOP_KEYS)
    # In file order, so the first problem named is the first a reader meets.
    name = top.text("name", REQUIRED, non_empty=True)
    seed = top.integer("seed", 0, Range(0, 2**63 - 1))
    max_time_s = top.number("max_time_s", 120.0, Range(0.0, MAX_TIME_S, lo_open=True))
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
        landing=flat(LandingPolicySpec, top.table("landing"), _LANDING),
        camera=flat(CameraSpec, top.table("camera"), _CAMERA),
        disturbance=flat(DisturbanceSpec, top.table("disturbance"), _DISTURBANCE),
        vehicle=flat(VehicleSpec, top.table("vehicle"), _VEHICLE),
        sim=_sim(top.table("sim")),
        realism=parse_realism(top.table("realism")),
        faults=_faults(top.table("faults"), uavs),
        description=top.text("description", ""),
        source_path=source,
    )
    _check_travel(top, scenario)
    return scenario


def _check_travel(top: Table, scenario: Scenario) -> None:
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
_WORLD = Range(-MAX_TRAVEL_M / 2, MAX_TRAVEL_M / 2)
_HORIZONTAL = Range(-1000.0, 1000.0)
_HEIGHT = Range(0.0, 500.0)
_ROVER_SPEED = Range(0.0, MAX_ROVER_SPEED_MPS)


# --- keys -------------------------------------------------------------------------------


_LANDING: dict[str, Reader] = {
    "policy": lambda t, name, default: t.choice(name, default, LANDING_POLICIES),
    "max_yaw_rate_dps": num(Range(0.0, 360.0)),
    "max_accel_mps2": num(Range(0.0, 50.0)),
    "settle_s": num(Range(0.0, 600.0)),
    "headings_deg": lambda t, name, default: bounded_count(
        t, name, t.numbers(name, default, (Range(-360.0, 360.0),), min_count=1), 36
    ),
    "heading_tolerance_deg": num(Range(0.0, 180.0, lo_open=True)),
    "min_window_s": num(Range(0.0, 600.0)),
    "straight_max_lateral_mps2": num(Range(0.0, 50.0, lo_open=True)),
    "straight_max_yaw_rate_dps": num(Range(0.0, 360.0, lo_open=True)),
}

_CAMERA: dict[str, Reader] = {
    "width_px": integer(Range(16, MAX_CAMERA_PX)),
    "height_px": integer(Range(16, MAX_CAMERA_PX)),
    "hfov_deg": num(Range(1.0, 179.0, lo_open=True, hi_open=True)),
    "tilt_deg": num(Range(0.0, 90.0)),
    "rate_hz": num(Range(0.0, 240.0, lo_open=True)),
}

_DISTURBANCE: dict[str, Reader] = {
    "pixel_noise_px": num(Range(0.0, 100.0)),
    "frame_dropout": num(Range(0.0, 1.0, hi_open=True)),
    "wind_mps": vec(Range(-50.0, 50.0), Range(-50.0, 50.0)),
    "gust_std_mps": num(Range(0.0, 20.0)),
    "gust_tau_s": num(Range(0.01, 1e4)),
}

_VEHICLE: dict[str, Reader] = {
    "mass_kg": num(Range(0.05, 100.0)),
    "hover_thrust": num(Range(0.0, 1.0, lo_open=True, hi_open=True)),
    "attitude_tau_s": num(Range(0.005, 5.0)),
    "thrust_tau_s": num(Range(0.005, 5.0)),
    "max_tilt_deg": num(Range(0.0, 89.0, lo_open=True)),
    "max_tilt_rate_dps": num(Range(0.0, 3600.0, lo_open=True)),
    "max_yaw_rate_dps": num(Range(0.0, 3600.0, lo_open=True)),
    "drag_per_s": num(Range(0.0, 10.0)),
    "max_touchdown_speed_mps": num(Range(0.0, 20.0, lo_open=True)),
}

_SIM: dict[str, Reader] = {
    "physics_dt_s": num(Range(MIN_PHYSICS_DT_S, 0.05)),
    "control_rate_hz": num(Range(1.0, 1000.0)),
}

_UAV: dict[str, Reader] = {
    "id": integer(Range(1, MAX_UAV_ID)),
    "offset_m": vec(_HORIZONTAL, _HORIZONTAL, _HEIGHT),
    "goal_m": vec(_WORLD, _WORLD, _HEIGHT),
}


_TIME = num(AT_LEAST_0)
_DURATION = num(ABOVE_0)
_FAULTS: dict[str, Reader] = {
    "camera_freeze_at_s": _TIME,
    "camera_stop_at_s": _TIME,
    "camera_resume_at_s": _TIME,
    "link_loss": num(Range(0.0, 1.0, hi_open=True)),
    "link_latency_s": num(Range(0.0, 5.0)),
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
    "uav": lambda t, name, default: t.numbers(name, default, (Range(lo=1),), min_count=1),
}


# --- sections with rules across keys ------------------------------------------------------


def _faults(t: Table, uavs: tuple[UavSpec, ...]) -> FaultSpec:
    """SPEC §5.5; ``uav`` must name UAVs of this scenario, a resume must follow its fault."""
    spec = flat(FaultSpec, t, _FAULTS)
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


def _sim(t: Table) -> SimSpec:
    """The companion cannot run more often than the physics steps."""
    sim = flat(SimSpec, t, _SIM)
    if sim.control_rate_hz * sim.physics_dt_s > 1.0 + 1e-9:
        limit = f"a rate <= 1 / sim.physics_dt_s = {1.0 / sim.physics_dt_s:g} Hz"
        raise t.error("control_rate_hz", limit, f"{sim.control_rate_hz:g}")
    return sim


def _uavs(top: Table) -> tuple[UavSpec, ...]:
    expected = "one or more [[uav]] tables"
    raw = top.data.get("uav")
    if raw is None:
        raise top.error("uav", expected, "nothing (the key is required)")
    if not isinstance(raw, list) or not raw or not all(isinstance(u, Mapping) for u in raw):
        raise top.error("uav", expected, show(raw))
    if len(raw) > MAX_UAVS:
        expected = f"at most {MAX_UAVS} [[uav]] tables (the rover's landing queue holds {MAX_UAVS})"
        raise top.error("uav", expected, f"{len(raw)}")
    uavs = tuple(flat(UavSpec, Table(u, f"uav[{i}]", top.source), _UAV) for i, u in enumerate(raw))
    for i, uav in enumerate(uavs):
        earlier = [u.id for u in uavs[:i]]
        if uav.id in earlier:
            raise top.error(
                f"uav[{i}].id", f"an id no other UAV has (taken: {earlier})", str(uav.id)
            )
    return uavs


def _rover(t: Table) -> RoverSpec:
    t.allow_only([f.name for f in fields(RoverSpec)])
    defaults = {f.name: default_of(f) for f in fields(RoverSpec)}
    speed_mps, speed_profile = _rover_speed(t, defaults["speed_mps"])
    pad_size_m = t.number("pad_size_m", defaults["pad_size_m"], Range(0.1, 10.0))
    body = t.numbers("body_size_m", None, (ABOVE_0, ABOVE_0))
    if body is None:
        length, width = defaults["body_size_m"]
        body = (max(length, pad_size_m), max(width, pad_size_m))
    elif min(body) < pad_size_m:
        raise t.error(
            "body_size_m", f"[length, width] each >= pad_size_m = {pad_size_m:g}", show(list(body))
        )
    return RoverSpec(
        path=_path(t.table("path", required=True, expected=_PATH_EXPECTED)),
        speed_mps=speed_mps,
        speed_profile=speed_profile,
        pad_height_m=t.number("pad_height_m", defaults["pad_height_m"], Range(0.0, 5.0)),
        pad_size_m=pad_size_m,
        body_size_m=(body[0], body[1]),
    )


def _rover_speed(t: Table, default_mps: float) -> tuple[float | None, tuple[Vec2, ...] | None]:
    """Exactly one of a constant speed and a profile, so the rover's motion is never ambiguous."""
    if "speed_mps" in t.data and "speed_profile" in t.data:
        raise t.error(
            "speed_profile", "either rover.speed_mps or rover.speed_profile, not both", "both"
        )
    if "speed_profile" not in t.data:
        return t.number("speed_mps", default_mps, _ROVER_SPEED), None
    profile = t.pairs("speed_profile", REQUIRED, min_count=1)
    bounded_count(t, "speed_profile", profile, MAX_SPEED_KNOTS)
    for i, (time_s, speed) in enumerate(profile):
        key = f"speed_profile[{i}]"
        if speed not in _ROVER_SPEED or time_s not in Range(0.0, MAX_TIME_S):
            expected = (
                f"[t_s, v_mps] with t_s in [0, {MAX_TIME_S:g}], {_ROVER_SPEED.describe('v_mps')}"
            )
            raise t.error(key, expected, show(list(profile[i])))
        if i > 0 and time_s <= profile[i - 1][0]:
            expected = f"[t_s, v_mps] with t_s > {profile[i - 1][0]:g} (times strictly increase)"
            raise t.error(key, expected, show(list(profile[i])))
    return None, profile


_PATH_EXPECTED = 'an inline table such as { kind = "straight", heading_deg = 0 }'
_PATH_KINDS: dict[str, type] = {
    "straight": StraightPath,
    "waypoints": WaypointPath,
    "sine": SinePath,
    "staircase": StaircasePath,
}

_PATH_READERS: dict[str, Reader] = {
    "heading_deg": num(Range(-360.0, 360.0)),
    "points": lambda t, name, default: bounded_count(
        t, name, t.pairs(name, default, min_count=2), MAX_WAYPOINTS, _WORLD
    ),
    "loop": lambda t, name, default: t.flag(name, default),
    # A sharp corner (radius 0) needs an infinite yaw rate: the rover's motion refuses it.
    "corner_radius_m": num(Range(0.0, 1e4, lo_open=True)),
    "amplitude_m": num(Range(0.0, 1e3)),
    "wavelength_m": num(Range(1.0, 1e5)),
    "step_length_m": num(Range(0.5, 1e4)),
    "step_width_m": nonzero_num,
}


def _path(t: Table) -> PathSpec:
    kind = t.choice("kind", REQUIRED, tuple(_PATH_KINDS))
    path = flat(_PATH_KINDS[kind], t, _PATH_READERS, also=("kind",))
    if isinstance(path, WaypointPath):
        _check_waypoints(t, path)
    if isinstance(path, StaircasePath):
        _check_staircase(t, path)
    return path


def _check_waypoints(t: Table, path: WaypointPath) -> None:
    """Zero-length legs have no heading, and corner arcs must fit on the legs they join."""
    points = path.points
    for i in range(1, len(points)):
        if points[i] == points[i - 1]:
            raise t.error(
                f"points[{i}]", "a point different from the one before", show(list(points[i]))
            )
    if path.loop and points[-1] == points[0]:
        expected = "a last point different from the first (loop = true closes the path itself)"
        raise t.error(f"points[{len(points) - 1}]", expected, show(list(points[-1])))
    _check_corners_fit(t, points, path.loop, path.corner_radius_m)


def _check_corners_fit(t: Table, points: Sequence[Vec2], loop: bool, radius_m: float) -> None:
    n = len(points)
    corners = range(n) if loop else range(1, n - 1)
    turns = {i: _turn_rad(points, i) for i in corners}
    for i, turn in turns.items():
        if radius_m > 0.0 and turn > math.pi - 1e-6:
            expected = "a point where the path does not double back (no arc rounds a U-turn)"
            raise t.error(f"points[{i}]", expected, show(list(points[i])))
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


def _check_staircase(t: Table, path: StaircasePath) -> None:
    """Every step is a leg with a 90° arc at each end, so it must be at least 2·r long."""
    shortest = min(path.step_length_m, abs(path.step_width_m))
    if 2.0 * path.corner_radius_m > shortest * (1.0 + 1e-9):
        expected = f"a radius <= half the shorter step ({shortest / 2.0:g} m)"
        raise t.error("corner_radius_m", expected, f"{path.corner_radius_m:g}")
