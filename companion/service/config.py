"""The companion service's TOML config, validated once at the edge into typed settings.

Every problem is reported with the file and the key that holds it (``key
'vehicle.connection_url': expected ...``), all of them at once, so
``companion check-config`` in a deploy script shows the whole list. The
table reader and the rover-link table are the rover daemon's own
(``rover_link.daemon_config``), so both services speak one config dialect
and one ``[rover_link]`` table means the same on both ends.

The core never reads files: ``ServiceConfig.pipeline_config()`` turns the
validated figures into the ``PipelineConfig`` the pipeline takes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.approach.intercept import InterceptConfig
from companion.control.attitude_mapping import AttitudeLimits
from companion.control.error_state import Station
from companion.control.landing_controller import ControllerConfig
from companion.estimation.camera_geometry import CameraIntrinsics
from companion.estimation.estimator_factory import ESTIMATOR_NAMES, Calibration, vision_config
from companion.landing.automaton import AutomatonConfig
from companion.pipeline import PipelineConfig
from companion.safety.geofence import GeofenceConfig
from companion.safety.supervisor import EngageConfig, SupervisorConfig
from companion.safety.watchdog import WatchdogConfig
from companion.sensing.camera_source import CameraConfig, CameraConfigError
from rover_link.daemon_config import (
    ConfigError,
    ConfigTable,
    LinkSettings,
    link_settings,
    read_toml,
)

__all__ = [
    "ConfigError",
    "LiveSettings",
    "LogSettings",
    "ServiceConfig",
    "load_service_config",
    "parse_service_config",
]

URL_SCHEMES = ("udpin://", "udpout://", "udp://", "tcpin://", "tcpout://", "serial://")
CAMERA_ESTIMATORS = ("vision", "cooperative")


@dataclass(frozen=True)
class VehicleSettings:
    connection_url: str
    system_id: int | None = None
    connect_timeout_s: float = 30.0
    ready_timeout_s: float = 30.0
    hover_thrust: float = 0.5
    max_tilt_deg: float = 35.0
    drag_per_s: float = 0.25
    """The airframe's linear drag (PX4's ``EKF2_MCOEF`` idea, per second): the intercept
    to a fast rover plans its braking with it (``companion.approach``)."""
    rotor_radius_m: float = 0.0
    """The airframe's rotor radius: the controller allows for ground effect in the last
    rotor diameters of LAND (0: no allowance)."""


@dataclass(frozen=True)
class MissionSettings:
    uav_id: int
    estimator: str
    station_behind_m: float
    station_left_m: float
    station_height_m: float
    goal_m: tuple[float, float, float] | None = None
    goal_radius_m: float = 1.0
    control_rate_hz: float = 50.0
    status_rate_hz: float = 5.0
    output: str = "setpoints"
    """"setpoints": the companion flies (when engaged); "landing_target": it never flies and
    sends its estimate of the pad as MAVLink LANDING_TARGET, for the autopilot's own
    precision landing (PX4 precland, ArduPilot PLND)."""


OUTPUTS = ("setpoints", "landing_target")


@dataclass(frozen=True)
class VisionSettings:
    width_px: int = 640
    height_px: int = 480
    hfov_deg: float = 90.0
    tilt_deg: float = 45.0
    pad_height_m: float = 0.4
    pixel_noise_px: float = 0.0
    focal_px: float | None = None
    """The calibration (OpenCV ``calibrateCamera``: fx = fy, cx, cy, k1, k2) where one was
    made; without ``focal_px`` the pinhole of ``hfov_deg``. The estimator undistorts with it."""
    principal_px: tuple[float, float] | None = None
    k1: float = 0.0
    k2: float = 0.0
    capture_latency_s: float = 0.0
    """The camera pipeline's nominal capture-to-delivery delay (frames are stamped on
    arrival); ``capture_jitter_s`` its spread, counted as measurement noise."""
    capture_jitter_s: float = 0.0

    def calibration(self) -> Calibration | None:
        """The measured camera model, or None when only the field of view is known."""
        if self.focal_px is None and self.principal_px is None and not (self.k1 or self.k2):
            return None
        pinhole = CameraIntrinsics(self.width_px, self.height_px, self.hfov_deg)
        return Calibration(
            focal_px=pinhole.fx_px if self.focal_px is None else self.focal_px,
            principal_px=self.principal_px or (pinhole.cx_px, pinhole.cy_px),
            k1=self.k1,
            k2=self.k2,
        )


@dataclass(frozen=True)
class LogSettings:
    """``[log]``: where this companion records each flight (``companion.flight_log``).

    ``folder`` None: no log. Each run writes its own file
    ``uav<ID>_<UTC start>.mcap`` there. ``frame_rate_hz`` None ("all" in the
    file) keeps every consumed frame as PNG (replay runs the detector; large),
    a rate keeps that many JPEG frames per second (replay feeds the logged
    detections). ``max_size_mb``: rotate to a new segment at this size.
    ``keep_total_mb`` / ``keep_days``: before each flight, older logs in the
    folder are removed, oldest first, until the folder (with room for this
    flight) fits and none is older (``companion.flight_log.retention``).
    """

    folder: Path | None = None
    frame_rate_hz: float | None = 5.0
    max_size_mb: float | None = None
    keep_total_mb: float | None = None
    keep_days: float | None = None


@dataclass(frozen=True)
class LiveSettings:
    """``[live]``: serve the flight to Foxglove over its WebSocket protocol while it flies.

    Off unless ``enabled = true``; bound to ``host`` (127.0.0.1: reachable
    only from the companion itself, e.g. through an SSH tunnel), ``port``.
    Needs ``pip install coopland[live]``; without it the flight goes on and
    says so once.
    """

    enabled: bool = False
    host: str = "127.0.0.1"
    port: int = 8765


@dataclass(frozen=True)
class SafetySettings:
    """``[safety]``: the geofence and how long waiting may last before landing clear."""

    geofence: GeofenceConfig = field(default_factory=GeofenceConfig)
    rally_m: tuple[float, float, float] | None = None
    rover_silent_abort_s: float = AutomatonConfig.rover_silent_abort_s
    rover_unsafe_abort_s: float = AutomatonConfig.rover_unsafe_abort_s
    max_wait_s: float = AutomatonConfig.max_wait_s


@dataclass(frozen=True)
class ServiceConfig:
    vehicle: VehicleSettings
    mission: MissionSettings
    rover_link: LinkSettings
    camera: CameraConfig | None = None
    vision: VisionSettings = field(default_factory=VisionSettings)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    source_path: str = ""
    log: LogSettings = field(default_factory=LogSettings)
    live: LiveSettings = field(default_factory=LiveSettings)
    engage: EngageConfig = field(default_factory=EngageConfig)
    safety: SafetySettings = field(default_factory=SafetySettings)

    @property
    def uses_camera(self) -> bool:
        return self.mission.estimator in CAMERA_ESTIMATORS

    def pipeline_config(self) -> PipelineConfig:
        """The pipeline's configuration, built exactly as fast mode builds it for an airframe."""
        m, v = self.mission, self.vision
        limits = AttitudeLimits(
            max_tilt_deg=self.vehicle.max_tilt_deg, hover_thrust=self.vehicle.hover_thrust
        )
        return PipelineConfig(
            uav_id=m.uav_id,
            station=Station(
                behind_m=m.station_behind_m, left_m=m.station_left_m, height_m=m.station_height_m
            ),
            controller=ControllerConfig(limits=limits, rotor_radius_m=self.vehicle.rotor_radius_m),
            intercept=InterceptConfig(drag_per_s=self.vehicle.drag_per_s),
            automaton=AutomatonConfig(
                has_goal=m.goal_m is not None,
                rover_silent_abort_s=self.safety.rover_silent_abort_s,
                rover_unsafe_abort_s=self.safety.rover_unsafe_abort_s,
                max_wait_s=self.safety.max_wait_s,
            ),
            goal_m=m.goal_m,
            rally_m=self.safety.rally_m,
            vision=vision_config(
                width_px=v.width_px,
                height_px=v.height_px,
                hfov_deg=v.hfov_deg,
                tilt_deg=v.tilt_deg,
                pad_height_m=v.pad_height_m,
                pixel_noise_px=v.pixel_noise_px,
                calibration=v.calibration(),
                capture_latency_s=v.capture_latency_s,
                capture_jitter_s=v.capture_jitter_s,
            ),
        )

    def supervisor_config(self) -> SupervisorConfig:
        """Who may engage, the watchdog, the geofence: what the safety supervisor takes."""
        return SupervisorConfig(
            uav_id=self.mission.uav_id,
            engage=self.engage,
            watchdog=self.watchdog,
            geofence=self.safety.geofence,
            goal_m=self.mission.goal_m,
            goal_radius_m=self.mission.goal_radius_m,
        )


def _engage(t: ConfigTable) -> EngageConfig:
    d = EngageConfig()
    settings = EngageConfig(rc=t.flag("rc", d.rc), rover=t.flag("rover", d.rover))
    t.close(tuple(sorted(t.used)))
    return settings


def _safety(t: ConfigTable) -> SafetySettings:
    d, g = SafetySettings(), GeofenceConfig()
    rally = t.numbers("rally_m", 3)
    fence = GeofenceConfig(
        ceiling_m=t.number("ceiling_m", g.ceiling_m, 2.0, high=500.0),
        floor_m=t.number("floor_m", g.floor_m, 0.0, high=50.0),
        floor_radius_m=t.number("floor_radius_m", g.floor_radius_m, 0.5, high=20.0),
        max_distance_m=t.number("max_distance_m", g.max_distance_m, 10.0, high=5000.0),
    )
    if fence.floor_m >= fence.ceiling_m:
        t.error("floor_m", f"a floor below ceiling_m = {fence.ceiling_m:g}", fence.floor_m)
    settings = SafetySettings(
        geofence=fence,
        rally_m=None if rally is None else (rally[0], rally[1], rally[2]),
        rover_silent_abort_s=t.number(
            "rover_silent_abort_s", d.rover_silent_abort_s, 1.0, high=600.0
        ),
        rover_unsafe_abort_s=t.number(
            "rover_unsafe_abort_s", d.rover_unsafe_abort_s, 1.0, high=3600.0
        ),
        max_wait_s=t.number("max_wait_s", d.max_wait_s, 10.0, high=7200.0),
    )
    t.close(tuple(sorted(t.used)))
    return settings


RETIRED_VEHICLE_KEYS = ("takeoff_altitude_m", "takeoff_timeout_s")
"""Keys of a service that took off by itself; it never does now, so they must not linger."""


def _vehicle(t: ConfigTable) -> VehicleSettings:
    for name in RETIRED_VEHICLE_KEYS:
        if name in t.data:
            t.used.add(name)
            t.error(name, "no such key: the companion never takes off by itself (remove it)")
    url = t.text("connection_url", None)
    if url and not url.startswith(URL_SCHEMES):
        t.error("connection_url", "a MAVSDK URL starting with " + " or ".join(URL_SCHEMES), url)
    system_id = t.optional_integer("system_id", 1, 255)
    settings = VehicleSettings(
        connection_url=url,
        system_id=system_id,
        connect_timeout_s=t.number("connect_timeout_s", 30.0, 0.0, low_open=True, high=600.0),
        ready_timeout_s=t.number("ready_timeout_s", 30.0, 0.0, low_open=True, high=600.0),
        hover_thrust=t.number("hover_thrust", 0.5, 0.0, low_open=True, high=0.9),
        max_tilt_deg=t.number("max_tilt_deg", 35.0, 0.0, low_open=True, high=60.0),
        drag_per_s=t.number("drag_per_s", 0.25, 0.0, high=10.0),
        rotor_radius_m=t.number("rotor_radius_m", 0.0, 0.0, high=2.0),
    )
    t.close(tuple(sorted(t.used)))
    return settings


def _mission(t: ConfigTable) -> MissionSettings:
    estimator = t.text("estimator", None, ESTIMATOR_NAMES)
    goal = t.numbers("goal_m", 3)
    settings = MissionSettings(
        uav_id=t.integer("uav_id", None, 1, 255),  # type: ignore[arg-type]
        estimator=estimator,
        station_behind_m=t.number("station_behind_m", None, -100.0, high=100.0),
        station_left_m=t.number("station_left_m", None, -100.0, high=100.0),
        station_height_m=t.number("station_height_m", None, 0.0, low_open=True, high=120.0),
        goal_m=None if goal is None else (goal[0], goal[1], goal[2]),
        goal_radius_m=t.number("goal_radius_m", 1.0, 0.0, low_open=True, high=100.0),
        control_rate_hz=t.number("control_rate_hz", 50.0, 1.0, high=500.0),
        status_rate_hz=t.number("status_rate_hz", 5.0, 0.1, high=50.0),
        output=t.text("output", "setpoints", OUTPUTS),
    )
    if settings.output == "landing_target" and estimator == "truth":
        t.error("output", 'an estimator that sees the pad for "landing_target"', estimator)
    t.close(tuple(sorted(t.used)))
    return settings


def _vision(t: ConfigTable) -> VisionSettings:
    d = VisionSettings()
    settings = VisionSettings(
        width_px=t.integer("width_px", d.width_px, 16, 4096),
        height_px=t.integer("height_px", d.height_px, 16, 4096),
        hfov_deg=t.number("hfov_deg", d.hfov_deg, 1.0, high=170.0),
        tilt_deg=t.number("tilt_deg", d.tilt_deg, 0.0, high=90.0),
        pad_height_m=t.number("pad_height_m", d.pad_height_m, 0.0, high=5.0),
        pixel_noise_px=t.number("pixel_noise_px", d.pixel_noise_px, 0.0, high=100.0),
        focal_px=t.number("focal_px", None, 0.0, low_open=True, high=1e5)
        if "focal_px" in t.data
        else None,
        principal_px=_pair(t.numbers("principal_px", 2)),
        k1=t.number("k1", 0.0, -10.0, high=10.0),
        k2=t.number("k2", 0.0, -10.0, high=10.0),
        capture_latency_s=t.number("capture_latency_s", 0.0, 0.0, high=2.0),
        capture_jitter_s=t.number("capture_jitter_s", 0.0, 0.0, high=1.0),
    )
    t.close(tuple(sorted(t.used)))
    return settings


def _pair(values: tuple[float, ...] | None) -> tuple[float, float] | None:
    return None if values is None else (values[0], values[1])


def _watchdog(t: ConfigTable) -> WatchdogConfig:
    d = WatchdogConfig()
    settings = WatchdogConfig(
        max_setpoint_age_s=t.number("max_setpoint_age_s", d.max_setpoint_age_s, 0.0, True, 1.0),
        max_frame_age_s=t.number("max_frame_age_s", d.max_frame_age_s, 0.0, True, 2.0),
        max_telemetry_age_s=t.number("max_telemetry_age_s", d.max_telemetry_age_s, 0.0, True, 2.0),
        hold_timeout_s=t.number("hold_timeout_s", d.hold_timeout_s, 0.0, True, 30.0),
        climb_thrust_margin=t.number("climb_thrust_margin", d.climb_thrust_margin, 0.0, high=0.3),
    )
    t.close(tuple(sorted(t.used)))
    return settings


def _log(t: ConfigTable, config_dir: Path) -> LogSettings:
    d = LogSettings()
    folder = t.text("folder", "") if "folder" in t.data else ""
    rate: float | None = d.frame_rate_hz
    raw_rate = t.data.get("frame_rate_hz")
    if isinstance(raw_rate, str):
        t.used.add("frame_rate_hz")
        rate = None
        if raw_rate != "all":
            t.error("frame_rate_hz", 'a rate in Hz >= 0, or "all"', raw_rate)
    else:
        rate = t.number("frame_rate_hz", d.frame_rate_hz or 0.0, 0.0, high=240.0)

    def optional_size(key: str) -> float | None:
        return t.number(key, 0.0, 0.0, low_open=True, high=1e6) if key in t.data else None

    max_mb, keep_mb, keep_days = (
        optional_size(k) for k in ("max_size_mb", "keep_total_mb", "keep_days")
    )
    t.close(("folder", "frame_rate_hz", "max_size_mb", "keep_total_mb", "keep_days"))
    return LogSettings(
        folder=(config_dir / folder) if folder else None,
        frame_rate_hz=rate,
        max_size_mb=max_mb,
        keep_total_mb=keep_mb,
        keep_days=keep_days,
    )


def _live(t: ConfigTable) -> LiveSettings:
    d = LiveSettings()
    settings = LiveSettings(
        enabled=t.flag("enabled", d.enabled),
        host=t.text("host", d.host),
        port=t.integer("port", d.port, 0, 65535),
    )
    t.close(tuple(sorted(t.used)))
    return settings


def _camera(data: Any, path: str, errors: list[str]) -> CameraConfig | None:
    if data is None:
        return None
    if not isinstance(data, Mapping):
        errors.append(f"{path}: key 'camera': expected a table, got {data!r}")
        return None
    try:
        return CameraConfig.from_table(data)
    except CameraConfigError as exc:
        errors.append(f"{path}: {exc}")
    except TypeError as exc:
        errors.append(f"{path}: key 'camera': {exc}")
    return None


def parse_service_config(data: Mapping[str, Any], source: str, config_dir: Path) -> ServiceConfig:
    """Validate parsed TOML; raises ConfigError listing every problem, each naming its key."""
    errors: list[str] = []
    top = ConfigTable(data, "", errors, source)
    vehicle = _vehicle(top.table("vehicle"))
    mission = _mission(top.table("mission"))
    # The link's role is this UAV: it MACs with its own key and trusts the rover's public key.
    uav_id = mission.uav_id if 1 <= mission.uav_id <= 255 else 1
    link = link_settings(top.table("rover_link"), config_dir, uav_id)
    vision = _vision(top.table("vision", required=False))
    watchdog = _watchdog(top.table("watchdog", required=False))
    log_settings = _log(top.table("log", required=False), config_dir)
    live = _live(top.table("live", required=False))
    engage = _engage(top.table("engage", required=False))
    safety = _safety(top.table("safety", required=False))
    top.used.add("camera")
    camera = _camera(data.get("camera"), source, errors)
    top.close(tuple(sorted(top.used)))
    if mission.estimator in CAMERA_ESTIMATORS and "camera" not in data:
        top.error("camera", f"a [camera] table: estimator {mission.estimator!r} needs a camera")
    if errors:
        raise ConfigError(errors)
    return ServiceConfig(
        vehicle, mission, link, camera, vision, watchdog, source, log_settings, live, engage, safety
    )


def load_service_config(path: str | Path) -> ServiceConfig:
    """Read and validate a config file; raises ConfigError naming the file and the keys."""
    return parse_service_config(read_toml(path), str(path), Path(path).resolve().parent)
