"""The rover daemon's TOML config, validated once at the edge into typed settings.

Every problem is reported, not only the first, each as one line naming the
file, the dotted key and what was expected (``rover.toml: key 'link.bind':
expected "host:port", got 'localhost'``), so ``check-config`` in systemd's
ExecStartPre shows an operator everything to fix at once. Nothing past this
module reads the file, the environment or the key file.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rover_link.codec import MAX_QUEUE_IDS, MAX_UAV_ID
from rover_link.config_table import FILE_KEY, ConfigError, ConfigTable, read_toml
from rover_link.landing_policy import LANDING_POLICIES, SafetyThresholds
from rover_link.landing_window import StraightBounds
from rover_link.link_config import (
    LINK_TRANSPORTS,
    MAX_LINK_AGE_S,
    LinkSettings,
    config_path,
    feed_public_keys,
    link_settings,
)
from rover_link.link_security import ROVER_ID, LinkKeys
from rover_link.route_geometry import PathGeometry, looped_waypoint_path, open_waypoint_path
from rover_link.transports.udp_radio import UdpSettings

__all__ = [
    "FILE_KEY",
    "LINK_TRANSPORTS",
    "ConfigError",
    "ConfigTable",
    "DaemonConfig",
    "LinkSettings",
    "check_config",
    "link_settings",
    "load_config",
    "read_toml",
]

ROVER_SOURCES = ("mavlink", "udp-state")
MAX_SOCKET_PATH = 107
MAX_HEADINGS = 36
STATE_FEED_RECEIVER_ID = 0xFE
"""The udp-state source's own id on the emulator's feed (it only listens: see link_security)."""


@dataclass(frozen=True)
class MavlinkSourceSettings:
    url: str
    baud: int
    system_id: int | None
    pad_offset_m: tuple[float, float, float]
    accel_tau_s: float


@dataclass(frozen=True)
class UdpStateSourceSettings:
    link: UdpSettings


@dataclass(frozen=True)
class RoverSettings:
    source: str
    max_age_s: float
    mavlink: MavlinkSourceSettings | None = None
    udp_state: UdpStateSourceSettings | None = None


@dataclass(frozen=True)
class QueueSettings:
    uav_ids: tuple[int, ...]
    landing_timeout_s: float
    state_file: Path | None = None
    """Where the schedule survives a restart (the unit's StateDirectory); None: not kept."""


MAX_ROUTE_POINTS = 1000


@dataclass(frozen=True)
class RouteSettings:
    """``[route]``: the rover's planned route in its own local frame (the frame of the
    states its source gives), for the landing window of policy "route"."""

    points: tuple[tuple[float, float], ...]
    loop: bool
    corner_radius_m: float
    bounds: StraightBounds
    max_off_route_m: float


@dataclass(frozen=True)
class ControlSettings:
    """``[control]``: the operator's local socket (``rover-link engage``); None: no socket."""

    socket: Path | None = None


@dataclass(frozen=True)
class DaemonConfig:
    rover: RoverSettings
    landing: SafetyThresholds
    queue: QueueSettings
    link: LinkSettings
    rate_hz: float
    source_path: str
    control: ControlSettings = ControlSettings()
    route: RouteSettings | None = None


def _rover(t: ConfigTable, config_dir: Path) -> RoverSettings:
    source = t.text("source", None, ROVER_SOURCES)
    max_age_s = t.number("max_age_s", 0.5, 0.0, low_open=True, high=MAX_LINK_AGE_S)
    if source == "mavlink":
        offset = t.numbers("pad_offset_m", 3, magnitude=10.0) or (0.0, 0.0, 0.0)
        mavlink = MavlinkSourceSettings(
            url=t.text("mavlink_url", None),
            baud=t.integer("mavlink_baud", 57_600, 1_200, 4_000_000),
            system_id=t.optional_integer("system_id", 1, 255),
            pad_offset_m=(offset[0], offset[1], offset[2]),
            accel_tau_s=t.number("accel_tau_s", 0.3, 0.0, high=10.0),
        )
        t.close(
            (
                "source",
                "max_age_s",
                "mavlink_url",
                "mavlink_baud",
                "system_id",
                "pad_offset_m",
                "accel_tau_s",
            )
        )
        return RoverSettings(source=source, max_age_s=max_age_s, mavlink=mavlink)
    if source == "udp-state":
        # The emulator signs rover states as the rover signs its flags, with a key of its own;
        # the daemon only listens, so the feed is one-way (see link_security).
        keys = LinkKeys(STATE_FEED_RECEIVER_ID, rover_public_keys=feed_public_keys(t, config_dir))
        udp = UdpSettings(bind=t.address("bind") or ("", 0), peers=(), keys=keys, one_way=True)
        t.close(("source", "max_age_s", "bind"))
        udp_state = UdpStateSourceSettings(udp)
        return RoverSettings(source=source, max_age_s=max_age_s, udp_state=udp_state)
    t.close(("source", "max_age_s"))
    return RoverSettings(source=source, max_age_s=max_age_s)


def _landing(t: ConfigTable) -> SafetyThresholds:
    defaults = SafetyThresholds()
    headings = t.numbers("headings_deg", None, magnitude=360.0)
    if headings is not None and not 1 <= len(headings) <= MAX_HEADINGS:
        t.error("headings_deg", f"1 to {MAX_HEADINGS} headings", list(headings))
    thresholds = SafetyThresholds(
        policy=t.text("policy", defaults.policy, LANDING_POLICIES),
        max_yaw_rate_dps=t.number("max_yaw_rate_dps", defaults.max_yaw_rate_dps, 0.0, high=360.0),
        max_accel_mps2=t.number("max_accel_mps2", defaults.max_accel_mps2, 0.0, high=50.0),
        settle_s=t.number("settle_s", defaults.settle_s, 0.0, high=600.0),
        headings_deg=headings,
        heading_tolerance_deg=t.number(
            "heading_tolerance_deg", defaults.heading_tolerance_deg, 0.0, high=180.0
        ),
        # "route" needs the rover's route ([route]) for its landing window; without one
        # no window goes out and "route" acts as "straight-only" (README, Landing policy).
        min_window_s=t.number("min_window_s", defaults.min_window_s, 0.0, high=600.0),
    )
    t.close(())
    return thresholds


def _route(t: ConfigTable) -> RouteSettings | None:
    """The route, if the table is there; a route the geometry refuses names ``route.points``."""
    if not t.data:
        t.close(())
        return None
    raw = t.get("points", True)
    points: list[tuple[float, float]] = []
    good = isinstance(raw, list) and 2 <= len(raw) <= MAX_ROUTE_POINTS
    for p in raw if isinstance(raw, list) else []:
        pair = isinstance(p, list) and len(p) == 2
        pair = pair and all(isinstance(v, int | float) and not isinstance(v, bool) for v in p)
        if not pair or not all(math.isfinite(v) and abs(v) <= 1e5 for v in p):
            good = False
            break
        points.append((float(p[0]), float(p[1])))
    if not good:
        expected = f"a list of 2 to {MAX_ROUTE_POINTS} [x, y] points (m) within ±1e5"
        t.error("points", expected, raw)
    defaults = StraightBounds()
    lateral = t.number("straight_max_lateral_mps2", defaults.max_lateral_mps2, 0.0, True, 50.0)
    yaw_rate = t.number("straight_max_yaw_rate_dps", defaults.max_yaw_rate_dps, 0.0, True, 360.0)
    valid = all(math.isfinite(v) and v > 0 for v in (lateral, yaw_rate))
    settings = RouteSettings(
        points=tuple(points),
        loop=t.flag("loop", False),
        corner_radius_m=t.number("corner_radius_m", 1.0, 0.0, low_open=True, high=1e4),
        bounds=StraightBounds(lateral, yaw_rate) if valid else defaults,
        max_off_route_m=t.number("max_off_route_m", 5.0, 0.0, low_open=True, high=1000.0),
    )
    t.close(())
    if good:
        try:
            route_path(settings)
        except ValueError as exc:
            t.error("points", f"a route that can be driven ({exc})", raw)
    return settings


def route_path(route: RouteSettings) -> PathGeometry:
    """The geometry of a configured route (``rover_link.route_geometry``)."""
    if route.loop:
        return looped_waypoint_path(route.points, route.corner_radius_m)
    return open_waypoint_path(route.points, route.corner_radius_m)


def _queue(t: ConfigTable, config_dir: Path) -> QueueSettings:
    value = t.get("uav_ids", True)
    ids: tuple[int, ...] = ()
    if value is not None:
        ok = (
            isinstance(value, list)
            and 0 < len(value) <= MAX_QUEUE_IDS
            and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
            and all(1 <= v <= MAX_UAV_ID for v in value)
            and len(set(value)) == len(value)
        )
        if ok:
            ids = tuple(value)
        else:
            t.error("uav_ids", f"1 to {MAX_QUEUE_IDS} distinct UAV ids in 1..{MAX_UAV_ID}", value)
    timeout = t.number("landing_timeout_s", None, 0.0, low_open=True, high=3600.0)
    state_file = config_path(t, "state_file", config_dir)
    t.close(())
    return QueueSettings(uav_ids=ids, landing_timeout_s=timeout, state_file=state_file)


def parse_config(data: Mapping[str, Any], source: str, config_dir: Path) -> DaemonConfig:
    """Validate parsed TOML; raises ConfigError with every problem found."""
    errors: list[str] = []
    top = ConfigTable(data, "", errors, source)
    queue = _queue(top.table("queue"), config_dir)
    link = link_settings(top.table("link"), config_dir, ROVER_ID, queue.uav_ids)
    rover = _rover(top.table("rover"), config_dir)
    landing = _landing(top.table("landing", required=False))
    route = _route(top.table("route", required=False))
    broadcast = top.table("broadcast", required=False)
    rate_hz = broadcast.number("rate_hz", 10.0, 0.0, low_open=True, high=100.0)
    broadcast.close(())
    control_table = top.table("control", required=False)
    control = ControlSettings(socket=config_path(control_table, "socket", config_dir))
    control_table.close(())
    if control.socket is not None and len(str(control.socket).encode()) > MAX_SOCKET_PATH:
        control_table.error("socket", f"a path of at most {MAX_SOCKET_PATH} bytes (AF_UNIX)")
    top.close(())
    if (
        link.transport == "udp"
        and rover.udp_state is not None
        and isinstance(link.settings, UdpSettings)
        and rover.udp_state.link.bind == link.settings.bind
        and link.settings.bind[1] != 0  # port 0: the kernel picks two different ports
    ):
        top.error("rover.bind", "an address other than link.bind", f"{link.settings.bind}")
    if errors:
        raise ConfigError(errors)
    return DaemonConfig(rover, landing, queue, link, rate_hz, source, control, route)


def load_config(path: str | Path) -> DaemonConfig:
    """Read and validate a config file; raises ConfigError naming the file and the keys."""
    return parse_config(read_toml(path), str(path), Path(path).resolve().parent)


def check_config(path: str | Path) -> list[str]:
    """Every problem in the config file, one line each; empty when it is good."""
    try:
        load_config(path)
    except ConfigError as exc:
        return exc.errors
    return []
