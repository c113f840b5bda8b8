"""A fast-mode log carries Foxglove's well-known schemas, decoded here with Foxglove's own
protobuf package (foxglove_schemas_protobuf), never with the project's code; the typed
channels beside them still replay bit for bit."""

from __future__ import annotations

import importlib
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from companion.flight_log.replay import replay
from emulator.recorded_run import run_fast_recorded
from emulator.scenario_loader import load_scenario

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios/paper-6b-straight-2mps.toml"
WELL_KNOWN = {
    "foxglove.FrameTransform",
    "foxglove.SceneUpdate",
    "foxglove.LocationFix",
    "foxglove.ImageAnnotations",
    "foxglove.Log",
    "foxglove.CameraCalibration",
}


def _foxglove_class(schema_name: str):
    short = schema_name.removeprefix("foxglove.")
    return getattr(importlib.import_module(f"foxglove_schemas_protobuf.{short}_pb2"), short)


@pytest.fixture(scope="module")
def fast_log(tmp_path_factory):
    """Fig. 6b with the camera (vision estimator): every message of the log, decoded."""
    path = tmp_path_factory.mktemp("foxglove") / "6b.mcap"
    result, _, files = run_fast_recorded(load_scenario(SCENARIO), path, "vision")
    assert result.success and files == [path]
    decoded: dict[str, list] = defaultdict(list)
    schemas = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            assert schema is not None
            if schema.encoding != "protobuf":
                continue
            assert channel.message_encoding == "protobuf"
            schemas[schema.name] = schema
            proto = _foxglove_class(schema.name)()
            proto.ParseFromString(message.data)
            decoded[channel.topic].append((message.log_time, schema.name, proto))
    return path, decoded, schemas


def _by_schema(decoded, name):
    return [(t, topic, m) for topic, items in decoded.items() for t, n, m in items if n == name]


def test_the_well_known_schemas_are_declared_as_foxglove_documents_them(fast_log):
    _, _, schemas = fast_log
    assert set(schemas) >= WELL_KNOWN
    for name, schema in schemas.items():
        files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
        declared = {f"{f.package}.{m.name}" for f in files.file for m in f.message_type}
        assert name in declared
        assert "google.protobuf.Timestamp" in declared  # its imports travel with it


def test_transforms_chain_world_rover_pad_and_world_uav_camera(fast_log):
    _, decoded, _ = fast_log
    edges = defaultdict(list)
    for _, _, tf in _by_schema(decoded, "foxglove.FrameTransform"):
        q = tf.rotation
        assert math.isclose(math.hypot(q.x, q.y, q.z, q.w), 1.0, rel_tol=1e-9)
        assert all(math.isfinite(v) for v in (tf.translation.x, tf.translation.y, tf.translation.z))
        edges[(tf.parent_frame_id, tf.child_frame_id)].append(tf)
    assert {
        ("world", "rover"),
        ("rover", "rover/pad"),
        ("world", "uav1"),
        ("uav1", "uav1/camera"),
    } <= set(edges)
    # The camera looks forward and 45° down (SPEC §3): optical z in the body frame.
    camera = edges[("uav1", "uav1/camera")][0].rotation
    axis = Rotation.from_quat([camera.x, camera.y, camera.z, camera.w]).apply([0.0, 0.0, 1.0])
    assert np.allclose(axis, [math.cos(math.pi / 4), 0.0, -math.sin(math.pi / 4)], atol=1e-12)
    # Image "down" (optical y) points to the ground when the body is level.
    down = Rotation.from_quat([camera.x, camera.y, camera.z, camera.w]).apply([0.0, 1.0, 0.0])
    assert down[2] < 0
    pad = edges[("rover", "rover/pad")][0].translation
    assert pad.z == pytest.approx(0.4)  # the scenario's pad height
    uav_start = edges[("world", "uav1")][0].translation
    rover_start = edges[("world", "rover")][0].translation
    assert uav_start.x - rover_start.x == pytest.approx(-8.0, abs=1e-6)  # 8 m behind
    assert uav_start.z == pytest.approx(10.0, abs=1e-6)


def test_scene_has_rover_pad_uav_and_the_estimated_pad_with_its_uncertainty(fast_log):
    _, decoded, _ = fast_log
    entities = defaultdict(list)
    for _, _, update in _by_schema(decoded, "foxglove.SceneUpdate"):
        for entity in update.entities:
            entities[entity.id].append(entity)
    assert {"rover", "pad", "uav1", "uav1/estimated_pad"} <= set(entities)
    assert entities["pad"][0].frame_id == "rover/pad"
    assert entities["uav1"][0].frame_id == "uav1"
    estimates = entities["uav1/estimated_pad"]
    with_ellipse = [e for e in estimates if e.cylinders]
    assert len(with_ellipse) > 10
    sizes = [(e.cylinders[0].size.x, e.cylinders[0].size.y) for e in with_ellipse]
    assert all(a >= b > 0 for a, b in sizes)  # major ≥ minor axis, both real
    assert all(e.frame_id == "world" and e.lifetime.seconds > 0 for e in estimates)


def test_location_fixes_put_the_run_at_the_emulated_px4s_home(fast_log):
    _, decoded, _ = fast_log
    uav = [m for _, m in ((t, m) for t, _, m in decoded["/uav1/location"])]
    rover = [m for _, _, m in decoded["/rover/location"]]
    assert uav and rover
    for fix in uav + rover:
        assert fix.latitude == pytest.approx(47.3977, abs=0.01)
        assert fix.longitude == pytest.approx(8.5456, abs=0.01)
    # 8 m behind the rover along world x (east) at the start: east of it by -8 m.
    metres_per_deg_lon = 111_320 * math.cos(math.radians(uav[0].latitude))
    assert (uav[0].longitude - rover[0].longitude) * metres_per_deg_lon == pytest.approx(
        -8, abs=0.1
    )


def test_image_annotations_mark_the_detection_and_the_predicted_pad_on_the_frame(fast_log):
    path, decoded, _ = fast_log
    frame_times = set()
    with open(path, "rb") as f:
        for _, _channel, message in make_reader(f).iter_messages(topics=["/uav1/frame"]):
            frame_times.add(message.log_time)
    annotations = decoded["/uav1/frame/annotations"]
    assert len(annotations) == len(frame_times) > 10
    offsets = []
    for log_time, _, a in annotations:
        assert log_time in frame_times
        for circle in a.circles:
            assert 0 <= circle.position.x <= 640 and 0 <= circle.position.y <= 480
            assert circle.diameter > 0
        loops = [p for p in a.points if len(p.points) == 4]
        if a.circles and loops:
            centre = np.mean([[p.x, p.y] for p in loops[0].points], axis=0)
            offsets.append(np.hypot(*(centre - [a.circles[0].position.x, a.circles[0].position.y])))
    # The estimate, projected through the pipeline's camera, lands on the detected blob.
    assert len(offsets) > 5 and np.median(offsets) < 15.0


def test_mode_switches_are_log_lines(fast_log):
    _, decoded, _ = fast_log
    lines = [m for _, _, m in decoded["/log"]]
    assert any("hover_track -> land" in m.message for m in lines)
    assert all(m.level == 2 and m.name == "companion.landing" for m in lines)  # INFO


def test_the_log_with_foxglove_channels_still_replays_bit_for_bit(fast_log):
    path, _, _ = fast_log
    report = replay(path)
    assert report.identical and report.setpoints_compared > 100


def _layout_topics(node, found: set[str]) -> set[str]:
    if isinstance(node, dict):
        for key, value in node.items():
            if key in ("imageTopic", "calibrationTopic", "followTopic", "topicToRender", "value"):
                found.add(value.split(".")[0])
            if key == "annotations":
                found.update(value)
            _layout_topics(value, found)
    elif isinstance(node, list):
        for item in node:
            _layout_topics(item, found)
    return found


def test_the_committed_layout_is_foxgloves_model_and_names_only_topics_a_log_has(fast_log):
    import json

    from companion.flight_log.foxglove_layout import layout_json

    committed = (REPO / "docs/foxglove/coopland-layout.json").read_text()
    assert committed == layout_json(
        1
    )  # regenerate with python -m companion.flight_log.foxglove_layout
    path, _, _ = fast_log
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    topics = {c.topic for c in summary.channels.values()}
    wanted = _layout_topics(json.loads(committed), set())
    assert "/uav1/frame" in wanted and "/uav1/command" in wanted
    assert wanted <= topics


def test_the_services_log_lines_land_on_log_at_the_log_clock(tmp_path):
    import logging

    from foxglove_schemas_protobuf.Log_pb2 import Log

    from companion.flight_log import FlightRecorder

    now = [12.5]
    recorder = FlightRecorder(tmp_path / "lines.mcap", clock_description="test clock")
    recorder.capture_log_lines(lambda: now[0])
    service = logging.getLogger("companion.service")
    previous = service.level
    service.setLevel(logging.INFO)
    try:
        service.info("offboard started: streaming setpoints at %d Hz", 50)
        now[0] = 13.0
        service.warning("rover link lost")
        logging.getLogger("companion.flight_log.segment_writer").error("never fed back")
        recorder.close()
        service.info("after close: not recorded")
    finally:
        service.setLevel(previous)
    with open(tmp_path / "lines.mcap", "rb") as f:
        got = [
            (m.log_time, Log.FromString(m.data))
            for _, _, m in make_reader(f).iter_messages(topics=["/log"])
        ]
    assert [(t, line.message, line.level) for t, line in got] == [
        (12_500_000_000, "offboard started: streaming setpoints at 50 Hz", Log.INFO),
        (13_000_000_000, "rover link lost", Log.WARNING),
    ]
    assert got[0][1].name == "companion.service" and got[0][1].timestamp.seconds == 12
