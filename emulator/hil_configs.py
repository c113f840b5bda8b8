"""The configs hil writes for its processes: what an integrator would write for each one.

Each companion and the rover daemon get a TOML file built from the scenario
(``fast_uav.pipeline_config`` gives the station, limits and goal fast mode
uses), checked by the services' own validators as they start. Under the
field profile a companion is configured as fast mode configures it
(``UavRealism.companion_config``): its camera's slightly wrong calibration,
the camera's nominal latency, the rotor radius — what an integrator writes
down for a vehicle, never the emulator's truth of one flight.
"""

from __future__ import annotations

import json
import math
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.pipeline import PipelineConfig
from emulator.fast_uav import pipeline_config
from emulator.realism.rover_broadcast import RoverBroadcast
from emulator.realism.uav_realism import UavRealism
from emulator.scenario import Scenario, StaircasePath, UavSpec, WaypointPath
from rover_link.key_files import public_bytes, signing_key

HOST = "127.0.0.1"
ROVER_STATE_RATE_HZ = 50.0


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):  # an inline table (the daemon's uav_keys_hex)
        pairs = ", ".join(f"{json.dumps(k)} = {_toml_value(v)}" for k, v in value.items())
        return "{ " + pairs + " }"
    return repr(float(value)) if isinstance(value, float) else str(value)


def toml_text(tables: dict[str, dict[str, Any]]) -> str:
    """A flat two-level TOML document (what both services' configs need)."""
    lines = []
    for name, table in tables.items():
        lines.append(f"[{name}]")
        lines.extend(f"{key} = {_toml_value(value)}" for key, value in table.items())
        lines.append("")
    return "\n".join(lines)


@dataclass(frozen=True)
class HilLog:
    """``--log`` in hil: each companion writes ``uav<ID>_<UTC start>.mcap`` into ``folder``.

    ``frame_rate_hz`` None keeps every frame (PNG), as ``--log-frame-rate all``.
    """

    folder: Path
    frame_rate_hz: float | None = 5.0
    max_size_mb: float | None = None

    def table(self) -> dict[str, Any]:
        table: dict[str, Any] = {
            "folder": str(self.folder.resolve()),
            "frame_rate_hz": "all" if self.frame_rate_hz is None else self.frame_rate_hz,
        }
        if self.max_size_mb is not None:
            table["max_size_mb"] = self.max_size_mb
        return table


@dataclass(frozen=True)
class HilKeys:
    """One run's link keys, made fresh (a real fleet's come from ``rover-link keygen``)."""

    rover_seed_hex: str
    uav_keys_hex: dict[int, str]
    feed_seed_hex: str
    """Signs the emulator's rover-state feed to the daemon (the rover's autopilot, here)."""

    @classmethod
    def generate(cls, uav_ids: list[int]) -> HilKeys:
        return cls(
            secrets.token_hex(32),
            {u: secrets.token_hex(32) for u in uav_ids},
            secrets.token_hex(32),
        )

    @staticmethod
    def public_hex(seed_hex: str) -> str:
        return public_bytes(signing_key(bytes.fromhex(seed_hex))).hex()


def companion_tables(
    spec: UavSpec,
    scenario: Scenario,
    estimator: str,
    mavlink_port: int,
    radio_bind_port: int,
    daemon_port: int,
    keys: HilKeys,
    camera_port: int | None,
    log: HilLog | None = None,
    live: tuple[str, int] | None = None,
    realism: UavRealism | None = None,
) -> dict[str, dict[str, Any]]:
    """The service config an integrator would write for this UAV (see companion/examples/)."""
    pc = pipeline_config(spec, scenario)
    if realism is not None:
        pc = realism.companion_config(pc)
    limits = pc.controller.limits
    mission: dict[str, Any] = {
        "uav_id": spec.id,
        "estimator": estimator,
        "station_behind_m": pc.station.behind_m,
        "station_left_m": pc.station.left_m,
        "station_height_m": pc.station.height_m,
        "control_rate_hz": scenario.sim.control_rate_hz,
    }
    if pc.goal_m is not None:
        mission["goal_m"] = list(pc.goal_m)
    cam = scenario.camera
    tables: dict[str, dict[str, Any]] = {
        "vehicle": {
            "connection_url": f"udpin://{HOST}:{mavlink_port}",
            "system_id": spec.id,
            "connect_timeout_s": 20.0,
            "ready_timeout_s": 20.0,
            "hover_thrust": limits.hover_thrust,
            "max_tilt_deg": limits.max_tilt_deg,
            "drag_per_s": pc.intercept.drag_per_s,
        },
        "mission": mission,
        "vision": {
            "width_px": cam.width_px,
            "height_px": cam.height_px,
            "hfov_deg": cam.hfov_deg,
            "tilt_deg": cam.tilt_deg,
            "pad_height_m": scenario.rover.pad_height_m,
            "pixel_noise_px": scenario.disturbance.pixel_noise_px,
            **_camera_calibration(pc),
        },
        "rover_link": {
            "transport": "udp",
            "bind": f"{HOST}:{radio_bind_port}",
            "peers": [f"{HOST}:{daemon_port}"],
            "key_hex": keys.uav_keys_hex[spec.id],
            "rover_public_key_hex": keys.public_hex(keys.rover_seed_hex),
            "max_age_s": 0.5,
        },
    }
    if pc.controller.rotor_radius_m > 0.0:
        tables["vehicle"]["rotor_radius_m"] = pc.controller.rotor_radius_m
    if camera_port is not None:
        tables["camera"] = {"kind": "emulator-stream", "host": HOST, "port": camera_port}
    if log is not None:
        tables["log"] = log.table()
    if live is not None:  # each companion serves its own view, on the runner's port + its id
        tables["live"] = {"enabled": True, "host": live[0], "port": live[1] + spec.id}
    return tables


def _camera_calibration(pc: PipelineConfig) -> dict[str, Any]:
    """``[vision]``'s calibration and latency keys, where the companion holds any."""
    intrinsics, vision = pc.vision.camera.intrinsics, pc.vision
    keys: dict[str, Any] = {}
    if intrinsics.focal_px is not None:
        keys["focal_px"] = intrinsics.focal_px
    if intrinsics.principal_px is not None:
        keys["principal_px"] = list(intrinsics.principal_px)
    if intrinsics.k1 or intrinsics.k2:
        keys.update(k1=intrinsics.k1, k2=intrinsics.k2)
    if vision.capture_latency_s > 0.0 or vision.capture_jitter_s > 0.0:
        keys.update(
            capture_latency_s=vision.capture_latency_s, capture_jitter_s=vision.capture_jitter_s
        )
    return keys


def daemon_tables(
    scenario: Scenario,
    state_port: int,
    daemon_port: int,
    uav_ports: list[int],
    keys: HilKeys,
    *,
    state_file: Path | None = None,
    route: dict[str, Any] | None = None,
) -> dict[str, dict[str, Any]]:
    """The rover daemon's config; ``state_file`` keeps its schedule across a restart,
    ``route`` is its ``[route]`` (``route_table``)."""
    landing = scenario.landing
    landing_table: dict[str, Any] = {
        "policy": landing.policy,
        "min_window_s": landing.min_window_s,
        "max_yaw_rate_dps": landing.max_yaw_rate_dps,
        "max_accel_mps2": landing.max_accel_mps2,
        "settle_s": landing.settle_s,
        "heading_tolerance_deg": landing.heading_tolerance_deg,
    }
    if landing.headings_deg is not None:
        landing_table["headings_deg"] = list(landing.headings_deg)
    return {
        "rover": {
            "source": "udp-state",
            "bind": f"{HOST}:{state_port}",
            "public_key_hex": keys.public_hex(keys.feed_seed_hex),
            "max_age_s": 0.5,
        },
        "landing": landing_table,
        "queue": {
            "uav_ids": [u.id for u in scenario.uavs],
            "landing_timeout_s": scenario.max_time_s,
            **({} if state_file is None else {"state_file": str(state_file)}),
        },
        "link": {
            "transport": "udp",
            "bind": f"{HOST}:{daemon_port}",
            "peers": [f"{HOST}:{p}" for p in uav_ports],
            "key_hex": keys.rover_seed_hex,
            "uav_keys_hex": {str(u): k for u, k in keys.uav_keys_hex.items()},
            "max_age_s": 0.5,
        },
        "broadcast": {"rate_hz": ROVER_STATE_RATE_HZ},
        **({} if route is None else {"route": route}),
    }


def route_table(scenario: Scenario, broadcast: RoverBroadcast) -> dict[str, Any] | None:
    """The scenario's path as the daemon's ``[route]``, in the rover's own frame, where the
    policy is "route" and the path is a field rover's kind of route: waypoints, or a
    staircase written out as the waypoints of every step the run can reach. A sine is no
    waypoint route: None, and the daemon's "route" then acts as "straight-only".

    The points go into the frame the rover's states are in (``broadcast``: in the field
    profile its origin and axes are its own).
    """
    landing, rover = scenario.landing, scenario.rover
    if landing.policy != "route":
        return None
    path = rover.path
    if isinstance(path, WaypointPath):
        points, loop, radius = list(path.points), path.loop, path.corner_radius_m
    elif isinstance(path, StaircasePath):
        top_speed = max(
            [rover.speed_mps or 0.0, *(v for _, v in rover.speed_profile or ())], default=0.0
        )
        steps = math.ceil(top_speed * scenario.max_time_s / path.step_length_m) + 2
        c, s = math.cos(math.radians(path.heading_deg)), math.sin(math.radians(path.heading_deg))
        local = [(0.0, 0.0)]
        for k in range(1, steps + 1):
            local += [(k * path.step_length_m, (k - 1) * path.step_width_m)]
            local += [(k * path.step_length_m, k * path.step_width_m)]
        points = [(x * c - y * s, x * s + y * c) for x, y in local]
        loop, radius = False, path.corner_radius_m
    else:
        return None
    return {
        "points": [
            list(broadcast.to_rover_frame(x - broadcast.origin_m[0], y - broadcast.origin_m[1]))
            for x, y in points
        ],
        "loop": loop,
        "corner_radius_m": radius,
        "straight_max_lateral_mps2": landing.straight_max_lateral_mps2,
        "straight_max_yaw_rate_dps": landing.straight_max_yaw_rate_dps,
    }
