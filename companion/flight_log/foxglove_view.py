"""What Foxglove's 3D, Map, Image and Log panels need, built from the typed messages of a cycle.

Why a view beside the typed channels: the typed messages (JSON) are what
replay reads back bit for bit; Foxglove's panels only understand its
well-known schemas. So each cycle is also described in those, encoded as
Foxglove documents them (protobuf, ``foxglove_schemas_protobuf``):

* ``foxglove.FrameTransform``: world → ``uavN`` (the autopilot's pose),
  ``uavN`` → ``uavN/camera`` (the mount, optical axes: x right, y down,
  z forward), world → ``rover`` (on the ground under the pad, heading) →
  ``rover/pad`` (the pad's top surface). The rover is the ground truth when
  the log has one (the emulator's), else what this UAV heard from the rover.
* ``foxglove.SceneUpdate``: the rover's body, the pad, each UAV (static
  shapes in their own frames, re-sent once a second so a viewer joining or
  seeking late still has them) and each UAV's estimated pad with its 2σ
  uncertainty ellipse (world frame, at up to ``ESTIMATE_RATE_HZ``).
* ``foxglove.LocationFix``: the UAVs and the rover on the Map panel, from
  the world position and the geodetic origin of the world frame (when known).
* ``foxglove.ImageAnnotations``: on every logged frame, the detection
  (circle of the blob's area) and the predicted pad (the estimate projected
  through the camera model the pipeline uses), stamped with the frame's time.
* ``foxglove.CameraCalibration``: the pinhole the pipeline assumes, so the
  3D panel can show the image in the scene.
* ``foxglove.Log``: the service's log lines (``LogLineHandler``).

Everything here is a pure function of the messages and the log clock, so a
fast-mode log stays a pure function of its scenario and seed.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CircleAnnotation_pb2 import CircleAnnotation
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point2_pb2 import Point2
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.TextAnnotation_pb2 import TextAnnotation
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.duration_pb2 import Duration
from google.protobuf.message import Message
from google.protobuf.timestamp_pb2 import Timestamp
from pymavlink.mavextra import gps_offset
from scipy.spatial.transform import Rotation

from companion.estimation.camera_geometry import (
    Attitude,
    MountedCamera,
    body_from_camera,
    world_offset_to_pixel,
)
from companion.flight_log.config_record import ConfigRecord
from companion.flight_log.topics import Channel
from companion.flight_log.wire_schema import WireSchema, protobuf_schema
from companion.messages import Detection, RoverState, TargetEstimate, VehicleTelemetry
from companion.pipeline import CycleInputs, CycleOutputs

WORLD = "world"
ROVER = "rover"
PAD = "rover/pad"
STATIC_PERIOD_NS = 1_000_000_000
ESTIMATE_RATE_HZ = 10.0
LOCATION_RATE_HZ = 5.0
PAD_SIZE_M = 1.0
ROVER_BODY_M = (2.0, 1.4)  # length × width, drawn under the pad (a picture, not the model)
ESTIMATE_SIGMAS = 2.0
KIND_PREFIX = "foxglove."  # channel metadata kind: never a typed kind, so readers skip these

FoxgloveOut = tuple[Channel, WireSchema, bytes]


@dataclass(frozen=True)
class MapOrigin:
    """Where the world frame's origin is on the earth (for the Map panel)."""

    latitude_deg: float
    longitude_deg: float
    altitude_amsl_m: float

    def locate(self, position_m: tuple[float, float, float]) -> tuple[float, float, float]:
        lat, lon = gps_offset(self.latitude_deg, self.longitude_deg, position_m[0], position_m[1])
        return lat, lon, self.altitude_amsl_m + position_m[2]


def _rgba(r: float, g: float, b: float, a: float = 1.0) -> Color:
    return Color(r=r, g=g, b=b, a=a)


RED, GREEN, YELLOW = _rgba(0.9, 0.1, 0.1), _rgba(0.1, 0.9, 0.2), _rgba(1.0, 0.85, 0.1)
GREY, BLUE = _rgba(0.45, 0.45, 0.5), _rgba(0.2, 0.45, 0.95)
ESTIMATE_FILL = _rgba(1.0, 0.85, 0.1, 0.35)


def _stamp(t_ns: int) -> Timestamp:
    t_ns = max(0, t_ns)
    return Timestamp(seconds=t_ns // 1_000_000_000, nanos=t_ns % 1_000_000_000)


def _stamp_s(t_s: float) -> Timestamp:
    return _stamp(round(t_s * 1e9) if math.isfinite(t_s) else 0)


def quaternion_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quaternion:
    """The rotation Rz(yaw)·Ry(pitch)·Rx(roll) (``camera_geometry.body_rotation``)."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return Quaternion(
        x=sr * cp * cy - cr * sp * sy,
        y=cr * sp * cy + sr * cp * sy,
        z=cr * cp * sy - sr * sp * cy,
        w=cr * cp * cy + sr * sp * sy,
    )


@functools.cache
def _camera_quaternion(tilt_deg: float) -> tuple[float, float, float, float]:
    x, y, z, w = Rotation.from_matrix(body_from_camera(tilt_deg)).as_quat()
    return float(x), float(y), float(z), float(w)


def _transform(t_ns: int, parent: str, child: str, xyz: tuple[float, ...], q: Quaternion) -> bytes:
    return FrameTransform(
        timestamp=_stamp(t_ns),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=Vector3(x=xyz[0], y=xyz[1], z=xyz[2]),
        rotation=q,
    ).SerializeToString()


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, q: Quaternion | None = None) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=q or Quaternion(w=1.0))


def _entity(t_ns: int, frame: str, name: str, **shapes: list[Message]) -> SceneEntity:
    return SceneEntity(timestamp=_stamp(t_ns), frame_id=frame, id=name, frame_locked=True, **shapes)


def _channel(topic: str, kind: str, uav_id: int | None) -> Channel:
    return Channel(topic, KIND_PREFIX + kind, uav_id)


def _out(channel: Channel, message: Message) -> FoxgloveOut:
    return channel, protobuf_schema(type(message)), message.SerializeToString()


@functools.cache
def _uav_channels(uav_id: int) -> dict[str, Channel]:
    u = f"/uav{uav_id}"
    return {
        "tf": _channel(f"/tf/uav{uav_id}", "tf", uav_id),
        "tf_camera": _channel(f"/tf/uav{uav_id}/camera", "tf", uav_id),
        "scene": _channel(f"{u}/scene", "scene", uav_id),
        "estimate": _channel(f"{u}/scene/estimated_pad", "scene", uav_id),
        "location": _channel(f"{u}/location", "location", uav_id),
        "annotations": _channel(f"{u}/frame/annotations", "annotations", uav_id),
        "calibration": _channel(f"{u}/camera_info", "calibration", uav_id),
    }


ROVER_TF = _channel("/tf/rover", "tf", None)
PAD_TF = _channel("/tf/rover/pad", "tf", None)
ROVER_SCENE = _channel("/rover/scene", "scene", None)
ROVER_LOCATION = _channel("/rover/location", "location", None)
LOG_CHANNEL = _channel("/log", "log", None)


def uav_frame(uav_id: int) -> str:
    return f"uav{uav_id}"


def camera_frame(uav_id: int) -> str:
    """The frame the camera images name (``CompressedImage.frame_id``)."""
    return f"uav{uav_id}/camera"


def _rover_static(t_ns: int, pad_height_m: float) -> SceneUpdate:
    length, width = ROVER_BODY_M
    body_height = max(0.05, pad_height_m - 0.02)
    body = CubePrimitive(
        pose=_pose(z=body_height / 2), size=Vector3(x=length, y=width, z=body_height), color=GREY
    )
    pad = CubePrimitive(
        pose=_pose(z=-0.01), size=Vector3(x=PAD_SIZE_M, y=PAD_SIZE_M, z=0.02), color=RED
    )
    return SceneUpdate(
        entities=[
            _entity(t_ns, ROVER, "rover", cubes=[body]),
            _entity(t_ns, PAD, "pad", cubes=[pad]),
        ]
    )


def _uav_static(t_ns: int, uav_id: int) -> SceneUpdate:
    arm = 0.45  # a 450-class quadrotor: two crossed arms and a body
    q45 = quaternion_zyx(0.0, 0.0, math.pi / 4)
    cubes = [
        CubePrimitive(pose=_pose(), size=Vector3(x=0.18, y=0.12, z=0.08), color=BLUE),
        CubePrimitive(pose=_pose(q=q45), size=Vector3(x=arm, y=0.03, z=0.02), color=BLUE),
        CubePrimitive(
            pose=_pose(q=quaternion_zyx(0.0, 0.0, -math.pi / 4)),
            size=Vector3(x=arm, y=0.03, z=0.02),
            color=BLUE,
        ),
        CubePrimitive(pose=_pose(x=0.12), size=Vector3(x=0.06, y=0.03, z=0.03), color=RED),
    ]
    return SceneUpdate(entities=[_entity(t_ns, uav_frame(uav_id), f"uav{uav_id}", cubes=cubes)])


def _ellipse(cov: tuple[float, float, float]) -> tuple[float, float, float]:
    """(major, minor, angle_rad) of the 1σ ellipse of a 2×2 covariance (xx, xy, yy)."""
    xx, xy, yy = cov
    mean, half_diff = (xx + yy) / 2, (xx - yy) / 2
    root = math.hypot(half_diff, xy)
    major, minor = math.sqrt(max(0.0, mean + root)), math.sqrt(max(0.0, mean - root))
    return major, minor, 0.5 * math.atan2(2 * xy, xx - yy)


def _estimate_scene(
    t_ns: int, uav_id: int, telemetry: VehicleTelemetry, estimate: TargetEstimate
) -> SceneUpdate:
    p, r = telemetry.position_m, estimate.rel_position_m
    centre = (p[0] + r[0], p[1] + r[1], p[2] + r[2])
    heading = quaternion_zyx(0.0, 0.0, estimate.rover_heading_rad)
    colour = ESTIMATE_FILL if estimate.valid else _rgba(0.6, 0.6, 0.6, 0.35)
    cubes = [
        CubePrimitive(
            pose=_pose(*centre, q=heading),
            size=Vector3(x=PAD_SIZE_M, y=PAD_SIZE_M, z=0.03),
            color=colour,
        )
    ]
    cylinders = []
    if estimate.position_cov_m2 is not None:
        major, minor, angle = _ellipse(estimate.position_cov_m2)
        cylinders.append(
            CylinderPrimitive(
                pose=_pose(*centre, q=quaternion_zyx(0.0, 0.0, angle)),
                size=Vector3(
                    x=max(0.01, 2 * ESTIMATE_SIGMAS * major),
                    y=max(0.01, 2 * ESTIMATE_SIGMAS * minor),
                    z=0.01,
                ),
                bottom_scale=1.0,
                top_scale=1.0,
                color=_rgba(1.0, 0.6, 0.0, 0.3),
            )
        )
    entity = _entity(t_ns, WORLD, f"uav{uav_id}/estimated_pad", cubes=cubes, cylinders=cylinders)
    entity.frame_locked = False
    entity.lifetime.CopyFrom(Duration(seconds=1))  # a stale estimate fades instead of lingering
    return SceneUpdate(entities=[entity])


def _calibration(t_ns: int, uav_id: int, camera: MountedCamera) -> CameraCalibration:
    i = camera.intrinsics
    return CameraCalibration(
        timestamp=_stamp(t_ns),
        frame_id=camera_frame(uav_id),
        width=i.width_px,
        height=i.height_px,
        distortion_model="plumb_bob",
        D=[0.0] * 5,
        K=[i.fx_px, 0.0, i.cx_px, 0.0, i.fy_px, i.cy_px, 0.0, 0.0, 1.0],
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[i.fx_px, 0.0, i.cx_px, 0.0, 0.0, i.fy_px, i.cy_px, 0.0, 0.0, 0.0, 1.0, 0.0],
    )


def _pad_corners_px(
    telemetry: VehicleTelemetry, estimate: TargetEstimate, camera: MountedCamera
) -> list[tuple[float, float]]:
    """The estimated pad's corners in the image (empty when any is behind the camera)."""
    c, s = math.cos(estimate.rover_heading_rad), math.sin(estimate.rover_heading_rad)
    half = PAD_SIZE_M / 2
    attitude = Attitude(telemetry.roll_rad, telemetry.pitch_rad, telemetry.yaw_rad)
    rx, ry, rz = estimate.rel_position_m
    corners = []
    for fx, fy in ((half, half), (-half, half), (-half, -half), (half, -half)):
        offset = (rx + c * fx - s * fy, ry + s * fx + c * fy, rz)
        pixel = world_offset_to_pixel(offset, attitude, camera)  # type: ignore[arg-type]
        if pixel is None:
            return []
        corners.append(pixel)
    return corners


def _annotations(
    t_s: float,
    detection: Detection | None,
    telemetry: VehicleTelemetry,
    estimate: TargetEstimate | None,
    camera: MountedCamera,
) -> ImageAnnotations:
    stamp = _stamp_s(t_s)
    out = ImageAnnotations()
    if detection is not None and detection.found and detection.pixel_xy is not None:
        u, v = detection.pixel_xy
        diameter = max(4.0, 2.0 * math.sqrt(max(detection.area_px, 0.0) / math.pi))
        out.circles.append(
            CircleAnnotation(
                timestamp=stamp,
                position=Point2(x=u, y=v),
                diameter=diameter,
                thickness=2.0,
                fill_color=_rgba(0, 0, 0, 0),
                outline_color=GREEN,
            )
        )
        out.texts.append(
            TextAnnotation(
                timestamp=stamp,
                position=Point2(x=u + diameter / 2 + 4, y=v),
                text="detected",
                font_size=14,
                text_color=GREEN,
                background_color=_rgba(0, 0, 0, 0.5),
            )
        )
    elif detection is not None:
        out.texts.append(
            TextAnnotation(
                timestamp=stamp,
                position=Point2(x=8, y=20),
                text="no detection",
                font_size=14,
                text_color=RED,
                background_color=_rgba(0, 0, 0, 0.5),
            )
        )
    if estimate is not None:
        corners = _pad_corners_px(telemetry, estimate, camera)
        if corners:
            out.points.append(
                PointsAnnotation(
                    timestamp=stamp,
                    type=PointsAnnotation.LINE_LOOP,
                    points=[Point2(x=u, y=v) for u, v in corners],
                    outline_color=YELLOW if estimate.valid else GREY,
                    thickness=2.0,
                )
            )
    return out


LOG_LEVELS = {
    logging.DEBUG: Log.DEBUG,
    logging.INFO: Log.INFO,
    logging.WARNING: Log.WARNING,
    logging.ERROR: Log.ERROR,
    logging.CRITICAL: Log.FATAL,
}


def log_line(t_ns: int, record: logging.LogRecord) -> FoxgloveOut:
    """One ``logging`` record as a ``foxglove.Log`` on ``/log``."""
    level = LOG_LEVELS.get(record.levelno, Log.UNKNOWN)
    message = Log(
        timestamp=_stamp(t_ns),
        level=level,
        message=record.getMessage(),
        name=record.name,
        file=record.pathname,
        line=record.lineno,
    )
    return _out(LOG_CHANNEL, message)


class FoxgloveView:
    """Per-log state of the Foxglove channels: what is due when (all on the log clock)."""

    def __init__(self, geodetic_origin: MapOrigin | None = None) -> None:
        self.geodetic_origin = geodetic_origin
        self.has_truth = False
        self._next_static_ns: dict[object, int] = {}
        self._next_estimate_ns: dict[int, int] = {}
        self._next_location_ns: dict[object, int] = {}

    def reset_static(self) -> None:
        """A new segment began: re-send the static shapes at once so it stands alone."""
        self._next_static_ns.clear()

    def _due(self, table: dict, key: object, t_ns: int, period_ns: int) -> bool:
        if t_ns < table.get(key, -1):
            return False
        table[key] = t_ns + period_ns
        return True

    def _location(
        self, channel: Channel, key: object, t_ns: int, position: tuple[float, float, float]
    ) -> Iterator[FoxgloveOut]:
        origin = self.geodetic_origin
        if origin is None or not self._due(
            self._next_location_ns, key, t_ns, round(1e9 / LOCATION_RATE_HZ)
        ):
            return
        lat, lon, alt = origin.locate(position)
        frame = uav_frame(key) if isinstance(key, int) else ROVER
        yield _out(
            channel,
            LocationFix(
                timestamp=_stamp(t_ns),
                frame_id=frame,
                latitude=lat,
                longitude=lon,
                altitude=alt,
                position_covariance_type=LocationFix.UNKNOWN,
            ),
        )

    def rover(self, t_ns: int, rover: RoverState) -> Iterator[FoxgloveOut]:
        """world → rover → pad, the rover's shapes (once a second) and its map position."""
        x, y, z = rover.position_m
        heading = quaternion_zyx(0.0, 0.0, rover.heading_rad)
        yield (
            ROVER_TF,
            protobuf_schema(FrameTransform),
            _transform(t_ns, WORLD, ROVER, (x, y, 0.0), heading),
        )
        if self._due(self._next_static_ns, ROVER, t_ns, STATIC_PERIOD_NS):
            pad = _transform(t_ns, ROVER, PAD, (0.0, 0.0, z), Quaternion(w=1.0))
            yield PAD_TF, protobuf_schema(FrameTransform), pad
            yield _out(ROVER_SCENE, _rover_static(t_ns, z))
        yield from self._location(ROVER_LOCATION, ROVER, t_ns, rover.position_m)

    def truth(
        self, t_ns: int, rover: RoverState | None, uavs: Mapping[int, VehicleTelemetry]
    ) -> Iterator[FoxgloveOut]:
        """The emulator's truth: the rover, and the UAVs no pipeline of this log describes."""
        if rover is not None:
            self.has_truth = True
            yield from self.rover(t_ns, rover)
        for uav_id, state in uavs.items():
            yield from self._uav_pose(t_ns, uav_id, state, MountedCamera())
            yield from self._location(
                _uav_channels(uav_id)["location"], uav_id, t_ns, state.position_m
            )

    def _uav_pose(
        self, t_ns: int, uav_id: int, telemetry: VehicleTelemetry, camera: MountedCamera
    ) -> Iterator[FoxgloveOut]:
        """world → uavN, and once a second uavN → its camera, its shape and the camera model."""
        ch = _uav_channels(uav_id)
        tf_schema = protobuf_schema(FrameTransform)
        q = quaternion_zyx(telemetry.roll_rad, telemetry.pitch_rad, telemetry.yaw_rad)
        yield (
            ch["tf"],
            tf_schema,
            _transform(t_ns, WORLD, uav_frame(uav_id), telemetry.position_m, q),
        )
        if self._due(self._next_static_ns, uav_id, t_ns, STATIC_PERIOD_NS):
            cx, cy, cz, cw = _camera_quaternion(camera.tilt_deg)
            yield (
                ch["tf_camera"],
                tf_schema,
                _transform(
                    t_ns,
                    uav_frame(uav_id),
                    camera_frame(uav_id),
                    (0.0, 0.0, 0.0),
                    Quaternion(x=cx, y=cy, z=cz, w=cw),
                ),
            )
            yield _out(ch["scene"], _uav_static(t_ns, uav_id))
            yield _out(ch["calibration"], _calibration(t_ns, uav_id, camera))

    def cycle(
        self,
        t_ns: int,
        record: ConfigRecord | None,
        inputs: CycleInputs,
        outputs: CycleOutputs,
        frame_logged: bool,
    ) -> Iterator[FoxgloveOut]:
        """One UAV's cycle: its pose, shapes, estimate, map position and image overlays."""
        telemetry = inputs.telemetry
        uav_id = record.uav_id if record is not None else 0
        ch = _uav_channels(uav_id)
        camera = record.pipeline.vision.camera if record is not None else MountedCamera()
        yield from self._uav_pose(t_ns, uav_id, telemetry, camera)
        if not self.has_truth and inputs.rover is not None:
            yield from self.rover(t_ns, inputs.rover)
        estimate = outputs.estimate
        if estimate is not None and self._due(
            self._next_estimate_ns, uav_id, t_ns, round(1e9 / ESTIMATE_RATE_HZ)
        ):
            yield _out(ch["estimate"], _estimate_scene(t_ns, uav_id, telemetry, estimate))
        yield from self._location(ch["location"], uav_id, t_ns, telemetry.position_m)
        if frame_logged and inputs.frame is not None:
            detection = outputs.detection
            if detection is not None and detection.t_s != inputs.frame.t_s:
                detection = None  # not this frame's answer
            annotations = _annotations(inputs.frame.t_s, detection, telemetry, estimate, camera)
            yield _out(ch["annotations"], annotations)
