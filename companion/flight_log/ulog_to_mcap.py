"""PX4's own flight log (ULog, ``.ulg``) as MCAP, to open beside a companion log in Foxglove.

A ground tool (``companion ulog FLIGHT.ulg``; needs ``pip install
coopland[ulog]``): it reads the ULog with pyulog, PX4's own parser, and
writes

* every logged topic on ``/px4/<topic>`` (``/px4/<topic>/<instance>`` for a
  second instance), each field as PX4 logged it, protobuf-encoded from the
  log's own message formats (``ulog_protobuf``);
* the same well-known schemas as a companion log: ``foxglove.FrameTransform``
  world → ``uavN/px4`` (PX4's ``vehicle_local_position`` and
  ``vehicle_attitude``, turned from NED/FRD into the project's world ENU /
  body FLU, the frames the companion's ``uavN`` uses), ``foxglove.LocationFix``
  from ``vehicle_global_position``, and PX4's log lines as ``foxglove.Log`` on
  ``/px4/log``;
* PX4's info fields and initial parameters as MCAP metadata.

Time base: a message's log time is its ULog ``timestamp`` (PX4's time since
boot). With ``--align COMPANION.mcap`` it is moved onto that companion log's
clock instead, using the readings of PX4's clock the companion recorded
(``/uavN/autopilot_time``): the offset is their median of (companion time −
PX4 boot time). Opened together, the two files then line up in Foxglove.
Messages PX4 logged before the companion's clock began (its time 0) have
no place on that clock and are left out (counted in the summary).
"""

from __future__ import annotations

import argparse
import heapq
import logging
import statistics
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.message import Message
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.writer import CompressionType, Writer
from scipy.spatial.transform import Rotation

from companion.flight_log.log_reader import FlightLog, LogReadError
from companion.flight_log.topics import AUTOPILOT_TIME
from companion.flight_log.ulog_protobuf import UlogTypes
from companion.flight_log.wire_schema import WireSchema, protobuf_schema

LIBRARY = "coopland ulog_to_mcap"
METADATA_NAME = "coopland.ulog"
# NED → ENU for vectors, and FLU → FRD for the body: R_enu_flu = P · R_ned_frd · F.
_P = Rotation.from_matrix([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_F = Rotation.from_matrix([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
# ULog log levels are syslog's, '0' (emergency) … '7' (debug).
_SYSLOG_TO_FOXGLOVE = {0: Log.FATAL, 1: Log.FATAL, 2: Log.FATAL, 3: Log.ERROR, 4: Log.WARNING,
                       5: Log.INFO, 6: Log.INFO, 7: Log.DEBUG}  # fmt: skip


class UlogConvertError(ValueError):
    """The ULog or the companion log to align with cannot be used."""


def topic_name(name: str, multi_id: int) -> str:
    return f"/px4/{name}" if multi_id == 0 else f"/px4/{name}/{multi_id}"


def companion_offset_ns(companion_log: str | Path) -> tuple[int, int]:
    """(companion time − PX4 boot time in ns, readings used) from a companion log's readings."""
    try:
        log = FlightLog(Path(companion_log))
        readings = [m.message for m in log.messages({AUTOPILOT_TIME})]
    except LogReadError as error:
        raise UlogConvertError(str(error)) from error
    if not readings:
        raise UlogConvertError(
            f"{companion_log}: no /uavN/autopilot_time readings (a log from before they were "
            "recorded, or a run without an autopilot): cannot line up the clocks"
        )
    offsets = [round(r.t_s * 1e9) - r.boot_time_us * 1000 for r in readings]
    return round(statistics.median(offsets)), len(offsets)


@dataclass
class Conversion:
    """What ``convert`` wrote."""

    out: Path
    topics: int = 0
    messages: int = 0
    offset_ns: int = 0
    readings: int = 0
    dropped_before_start: int = 0
    well_known: dict[str, int] = field(default_factory=dict)


def _stamp(t_ns: int) -> Timestamp:
    return Timestamp(seconds=t_ns // 1_000_000_000, nanos=t_ns % 1_000_000_000)


def _dataset(ulog: Any, name: str) -> Any | None:
    return next((d for d in ulog.data_list if d.name == name and d.multi_id == 0), None)


def _pose_transforms(ulog: Any, uav_id: int) -> Iterator[tuple[int, Message]]:
    """world → uavN/px4 at each attitude sample, with the latest local position."""
    attitude, position = (
        _dataset(ulog, "vehicle_attitude"),
        _dataset(ulog, "vehicle_local_position"),
    )
    if attitude is None or position is None:
        return
    t_att = attitude.data["timestamp"]
    q = np.column_stack([attitude.data[f"q[{i}]"] for i in (1, 2, 3, 0)]).astype(float)
    good = np.linalg.norm(q, axis=1) > 0.5
    t_pos = position.data["timestamp"]
    xyz = [position.data[k].astype(float) for k in ("x", "y", "z")]
    rotations = _P * Rotation.from_quat(q[good]) * _F
    child = f"uav{uav_id}/px4"
    for t_us, rot in zip(t_att[good].tolist(), rotations.as_quat().tolist(), strict=True):
        k = int(np.searchsorted(t_pos, t_us, side="right")) - 1
        if k < 0:
            continue
        north, east, down = (float(a[k]) for a in xyz)
        yield (
            t_us,
            FrameTransform(
                parent_frame_id="world",
                child_frame_id=child,
                translation=Vector3(x=east, y=north, z=-down),
                rotation=Quaternion(x=rot[0], y=rot[1], z=rot[2], w=rot[3]),
            ),
        )


def _location_fixes(ulog: Any, uav_id: int) -> Iterator[tuple[int, Message]]:
    data = _dataset(ulog, "vehicle_global_position")
    if data is None:
        return
    columns = [data.data[k].tolist() for k in ("timestamp", "lat", "lon", "alt")]
    for t_us, lat, lon, alt in zip(*columns, strict=True):
        yield (
            t_us,
            LocationFix(frame_id=f"uav{uav_id}/px4", latitude=lat, longitude=lon, altitude=alt),
        )


def _log_lines(ulog: Any) -> Iterator[tuple[int, Message]]:
    lines = list(ulog.logged_messages)
    for tagged in getattr(ulog, "logged_messages_tagged", {}).values():
        lines.extend(tagged)
    for line in sorted(lines, key=lambda m: m.timestamp):
        level = line.log_level - ord("0") if line.log_level >= ord("0") else line.log_level
        yield (
            line.timestamp,
            Log(
                level=_SYSLOG_TO_FOXGLOVE.get(level, Log.UNKNOWN), message=line.message, name="px4"
            ),
        )


def _stamped(items: Iterator[tuple[int, Message]]) -> Iterator[tuple[int, Message]]:
    """Each well-known message with its own ``timestamp`` set (PX4 boot time)."""
    for t_us, message in items:
        message.timestamp.CopyFrom(_stamp(t_us * 1000))
        yield t_us, message


Stream = Iterator[tuple[int, str, WireSchema, bytes]]


def _topic_stream(
    times: list[int], topic: str, schema: WireSchema, cls: type[Message], encode: Any
) -> Stream:
    for i, t_us in enumerate(times):
        yield t_us, topic, schema, cls(**encode(i)).SerializeToString()


def _well_known_stream(topic: str, items: Iterator[tuple[int, Message]]) -> Stream:
    for t_us, message in _stamped(items):
        yield t_us, topic, protobuf_schema(type(message)), message.SerializeToString()


def convert(
    ulog_path: str | Path,
    out_path: str | Path,
    *,
    align_with: str | Path | None = None,
    uav_id: int = 1,
) -> Conversion:
    """Write the ULog at ``ulog_path`` as MCAP at ``out_path`` (see the module docstring)."""
    from pyulog import ULog  # a ground tool's dependency: never imported on the vehicle

    try:
        ulog = ULog(str(ulog_path))
    except Exception as error:  # pyulog raises bare exceptions on a damaged file
        raise UlogConvertError(f"{ulog_path}: not a readable ULog ({error})") from error
    result = Conversion(Path(out_path))
    if align_with is not None:
        result.offset_ns, result.readings = companion_offset_ns(align_with)
    types = UlogTypes(ulog.message_formats)
    streams: list[Stream] = []
    for data in sorted(ulog.data_list, key=lambda d: (d.name, d.multi_id)):
        columns = {k: v.tolist() for k, v in data.data.items()}
        encode = types.row_encoder(data.name, columns)
        cls, schema = types.message_class(data.name), types.schema(data.name)
        topic = topic_name(data.name, data.multi_id)
        streams.append(_topic_stream(columns["timestamp"], topic, schema, cls, encode))
        result.topics += 1
    for topic, items in (
        (f"/tf/uav{uav_id}/px4", _pose_transforms(ulog, uav_id)),
        (f"/uav{uav_id}/px4/location", _location_fixes(ulog, uav_id)),
        ("/px4/log", _log_lines(ulog)),
    ):
        streams.append(_well_known_stream(topic, items))
    out = result.out
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="", library=LIBRARY)
        metadata = {
            "source": Path(ulog_path).name,
            "clock": (
                f"aligned: the companion log {Path(align_with).name}'s clock (PX4 boot time "
                f"+ {result.offset_ns} ns, median of {result.readings} readings)"
                if align_with is not None
                else "px4: PX4's time since boot (the ULog timestamp)"
            ),
            "offset_ns": str(result.offset_ns),
            "start_timestamp_us": str(ulog.start_timestamp),
        }
        writer.add_metadata(METADATA_NAME, metadata)
        writer.add_metadata("px4.info", {k: str(v) for k, v in ulog.msg_info_dict.items()})
        writer.add_metadata(
            "px4.initial_parameters", {k: repr(v) for k, v in ulog.initial_parameters.items()}
        )
        schema_ids: dict[str, int] = {}
        channel_ids: dict[str, int] = {}
        for t_us, topic, schema, payload in heapq.merge(*streams, key=lambda m: m[0]):
            log_time = t_us * 1000 + result.offset_ns
            if log_time < 0:
                result.dropped_before_start += 1
                continue
            channel = channel_ids.get(topic)
            if channel is None:
                sid = schema_ids.get(schema.name)
                if sid is None:
                    sid = schema_ids[schema.name] = writer.register_schema(
                        schema.name, schema.encoding, schema.data
                    )
                channel = channel_ids[topic] = writer.register_channel(
                    topic, schema.message_encoding, sid, {"source": "px4 ulog"}
                )
            writer.add_message(channel, log_time, payload, log_time)
            result.messages += 1
            if schema.name.startswith("foxglove."):
                result.well_known[schema.name] = result.well_known.get(schema.name, 0) + 1
        writer.finish()
    return result


def add_ulog_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("ulog", help="a PX4 flight log (.ulg)")
    parser.add_argument("-o", "--out", help="the MCAP file to write (default: ULOG with .mcap)")
    parser.add_argument(
        "--align",
        metavar="COMPANION.mcap",
        help="put the messages on this companion log's clock (from its PX4 time readings)",
    )
    parser.add_argument("--uav", type=int, default=1, help="the UAV id the frames are named by")


def run_ulog(args: argparse.Namespace) -> int:
    """Convert; exit 0 when written, 2 when the ULog or the companion log cannot be used."""
    out = Path(args.out) if args.out else Path(args.ulog).with_suffix(".mcap")
    try:
        result = convert(args.ulog, out, align_with=args.align, uav_id=args.uav)
    except UlogConvertError as error:
        print(f"companion ulog: {error}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as error:
        print(
            f"companion ulog: {error.name} is missing: pip install 'coopland[ulog]'",
            file=sys.stderr,
        )
        return 2
    line = f"{out}: {result.topics} PX4 topics, {result.messages} messages"
    if args.align:
        line += f", aligned with {args.align} (offset {result.offset_ns * 1e-9:+.6f} s)"
    if result.dropped_before_start:
        line += f", {result.dropped_before_start} logged before the companion's clock began"
    print(line)
    logging.getLogger(__name__).debug("well-known: %s", result.well_known)
    return 0
