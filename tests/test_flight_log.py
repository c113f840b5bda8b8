"""Flight logs: exact JSON for every message, schemas Foxglove reads, a recorder that never
takes the flight down, rotation, a reader for logs cut short, and the plot."""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import struct
import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

import companion.messages as messages_module
from companion.control.attitude_mapping import AttitudeLimits
from companion.control.error_state import Station
from companion.control.landing_controller import ControllerConfig
from companion.control.sdre_weights import SdreWeights
from companion.flight_log import FlightLog, FlightRecorder, LogReadError
from companion.flight_log import message_codec as codec
from companion.flight_log.config_record import ConfigRecord
from companion.flight_log.frame_codec import compressed_image_schema, decode_frame, encode_frame
from companion.flight_log.log_plots import render_log_plot
from companion.flight_log.replay import replay
from companion.landing.automaton import AutomatonConfig
from companion.messages import (
    AttitudeSetpoint,
    AutopilotTime,
    CameraFrame,
    ControlCommand,
    Detection,
    FlightMode,
    LandingFlag,
    ModeTransition,
    RoverState,
    TargetEstimate,
    UavPhase,
    UavStatus,
    VehicleTelemetry,
)
from companion.pipeline import PipelineConfig
from emulator.recorded_run import RecordedFastRun
from emulator.scenario_loader import load_scenario

REPO = Path(__file__).resolve().parents[1]
TWO_UAV = REPO / "scenarios/paper-9a-two-uav-straight.toml"
SINGLE_UAV = REPO / "scenarios/paper-6b-straight-2mps.toml"
FOXGLOVE_TYPES = {"boolean", "string", "number", "integer", "object", "array"}


def record_run(path: Path, scenario_path: Path = TWO_UAV, **recorder_options):
    recorder = FlightRecorder(path, clock_description="sim: emulator time", **recorder_options)
    result, _ = RecordedFastRun(load_scenario(scenario_path), recorder, "truth").run()
    recorder.close()
    return result, recorder


@pytest.fixture(scope="module")
def recorded_log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("log") / "run.mcap"
    result, _ = record_run(path)
    assert result.success
    return path


# --- codec -------------------------------------------------------------------------------

V1 = (0.1 + 0.2, -0.0, 5e-324)
V2 = (1 / 3, 1.7976931348623157e308, -123456.789e-12)
SAMPLES = [
    VehicleTelemetry(0.1 + 0.2, V1, V2, 1e-17, -2 / 3, math.pi, armed=False, landed=True),
    CameraFrame(1.5, np.zeros((2, 2, 3), np.uint8)),  # encoded by frame_codec, see below
    Detection(2 / 7, found=False),
    Detection(2 / 7, found=True, pixel_xy=(320.25, 1 / 9), area_px=1e-3),
    TargetEstimate(3.0, "truth", V1, V2, (0.0, 1e-300, -1e300), -math.pi, 1 / 7, valid=False),
    ModeTransition(4.02, 2, FlightMode.LAND, FlightMode.ABORTED, "flag dropped — ünïcode"),
    ControlCommand(5.0, FlightMode.GOAL, (*V1, *V2, 7.0), (1.0,) * 7, (0.5, 1 / 3) * 4, (*V1, 2.0)),
    AttitudeSetpoint(6.0, 0.1 + 0.7, -0.0, 2 / 3, 1e-9, 0.5000000000000001),
    RoverState(7.0, V1, V2, (0.0, 0.0, 9.80665), 1e-3, -1 / 3),
    LandingFlag(8.0, safe=True, cleared_uav_id=None, queue=(), seq=3),
    LandingFlag(8.0, safe=False, cleared_uav_id=2, queue=(2, 1), seq=2**40),
    UavStatus(9.0, 1, UavPhase.TAKING_OFF, seq=7),
    ConfigRecord(
        uav_id=2,
        estimator="truth",
        pipeline=PipelineConfig(
            uav_id=2,
            station=Station(behind_m=8.5, left_m=-4.0, height_m=9.6),
            controller=ControllerConfig(
                weights=SdreWeights.paper_literal(),
                limits=AttitudeLimits(max_tilt_deg=30.000000000000004, hover_thrust=0.43),
                use_care=True,
            ),
            automaton=AutomatonConfig(wait_after_landing_s=2.5, has_goal=True),
            goal_m=(30.0, -30.0, 10.1),
        ),
    ),
    ConfigRecord(uav_id=1, estimator="vision", pipeline=PipelineConfig(uav_id=1)),
    AutopilotTime(t_s=0.1 + 0.2, boot_time_us=2**53 + 1, unix_time_us=1_710_773_350_346_000),
    TargetEstimate(0.5, "vision", V1, V2, V1, 0.25, -0.0, position_cov_m2=(1e-3, -0.0, 2 / 3)),
]
CODEC_SAMPLES = [s for s in SAMPLES if not isinstance(s, CameraFrame)]


def _bits(value):
    """Everything in a message, floats as their exact bit patterns (so -0.0 ≠ 0.0)."""
    if dataclasses.is_dataclass(value):
        return tuple((f.name, _bits(getattr(value, f.name))) for f in dataclasses.fields(value))
    if isinstance(value, tuple):
        return tuple(_bits(v) for v in value)
    if isinstance(value, float):
        return ("f", struct.pack("<d", value))
    return value


def test_the_samples_cover_every_message_type_and_the_config():
    defined = {
        obj
        for name in messages_module.__all__
        if dataclasses.is_dataclass(obj := getattr(messages_module, name))
    }
    assert defined <= {type(s) for s in SAMPLES}
    assert ConfigRecord in {type(s) for s in SAMPLES}


def _assert_foxglove_readable(schema: dict, where: str) -> None:
    """The rules of Foxglove's JSON-schema parser: one type per property, no unions or null."""
    assert schema["type"] == "object", where
    for name, prop in schema["properties"].items():
        path = f"{where}.{name}"
        assert not {"anyOf", "oneOf", "allOf"} & set(prop), path
        assert prop.get("type") in FOXGLOVE_TYPES, (path, prop.get("type"))
        if prop["type"] == "object":
            _assert_foxglove_readable(prop, path)
        if prop["type"] == "array":
            assert prop["items"].get("type") in FOXGLOVE_TYPES - {"array"}, path
            if prop["items"]["type"] == "object":
                _assert_foxglove_readable(prop["items"], path)


@pytest.mark.parametrize("cls", sorted({type(s) for s in CODEC_SAMPLES}, key=lambda c: c.__name__))
def test_every_type_has_a_valid_json_schema_that_foxglove_can_read(cls):
    schema = codec.json_schema(cls)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["title"] == codec.schema_name(cls)
    _assert_foxglove_readable(schema, cls.__name__)
    json.dumps(schema, allow_nan=False)


@pytest.mark.parametrize("sample", CODEC_SAMPLES, ids=lambda s: type(s).__name__)
def test_every_message_round_trips_bit_for_bit_as_schema_valid_strict_json(sample):
    payload = codec.encode(sample)
    data = json.loads(payload, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    jsonschema.validate(data, codec.json_schema(type(sample)))
    decoded = codec.decode(type(sample), payload)
    assert decoded == sample
    assert _bits(decoded) == _bits(sample)


def test_non_finite_floats_round_trip_and_the_file_stays_strict_json():
    telemetry = VehicleTelemetry(math.nan, (math.inf, -math.inf, 0.0), (0.0,) * 3, 0.0, 0.0, 0.0)
    payload = codec.encode(telemetry)
    data = json.loads(payload, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert data["position_m"][:2] == [math.inf, -math.inf]  # ±1e999: JSON numbers
    decoded = codec.decode(VehicleTelemetry, payload)
    assert math.isnan(decoded.t_s)
    assert decoded.position_m == (math.inf, -math.inf, 0.0)
    infinite = dataclasses.replace(telemetry, t_s=0.0)  # ±inf alone still fits the schema
    jsonschema.validate(json.loads(codec.encode(infinite)), codec.json_schema(VehicleTelemetry))


def test_optional_fields_are_left_out_not_written_as_null():
    data = json.loads(codec.encode(LandingFlag(1.0, safe=True, cleared_uav_id=None)))
    assert "cleared_uav_id" not in data
    assert "null" not in codec.encode(Detection(0.0, found=False)).decode()


@pytest.mark.parametrize(
    "payload, error",
    [
        (b'{"t_s": 1.0, "found": "yes"}', "true or false"),
        (b'{"t_s": 1.0, "found": true, "colour": "red"}', "no field"),
        (b'{"found": true}', "missing field 't_s'"),
        (b'{"t_s": 1.0, "found": true, "pixel_xy": [1.0]}', "as a list"),
    ],
)
def test_decoding_refuses_json_that_does_not_fit_the_type(payload, error):
    with pytest.raises(codec.CodecError, match=error):
        codec.decode(Detection, payload)


def _test_image(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    image = np.zeros((48, 64, 3), np.uint8)
    image[..., 0] = np.linspace(0, 240, 64, dtype=np.uint8)  # headroom: the noise must not wrap
    image[10:30, 20:40] = (0, 0, 220)
    return image + rng.integers(0, 3, image.shape, dtype=np.uint8)


def test_frames_round_trip_lossless_as_png_and_close_as_jpeg_with_foxglove_fields():
    frame = CameraFrame(t_s=0.1 + 0.2, image_bgr=_test_image(), seq=42)
    schema = compressed_image_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    _assert_foxglove_readable(schema, "CompressedImage")
    for image_format in ("png", "jpeg"):
        payload = encode_frame(frame, "uav1/camera", image_format)
        data = json.loads(payload)
        jsonschema.validate(data, schema)
        assert data["timestamp"] == {"sec": 0, "nsec": 300_000_000}
        assert data["format"] == image_format
        decoded = decode_frame(payload)
        assert (decoded.t_s, decoded.seq) == (frame.t_s, 42)
        assert decoded.image_bgr.shape == frame.image_bgr.shape
        diff = np.abs(decoded.image_bgr.astype(int) - frame.image_bgr.astype(int))
        if image_format == "png":
            assert diff.max() == 0
        else:
            assert 0 < diff.mean() < 4


# --- recorder ----------------------------------------------------------------------------


def test_recorder_writes_one_channel_per_topic_on_one_stated_clock(recorded_log):
    with open(recorded_log, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: c for c in summary.channels.values()}
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        by_topic: dict[str, list[int]] = {}
        telemetry_times = []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            by_topic.setdefault(channel.topic, []).append(message.log_time)
            assert message.publish_time == message.log_time
            if channel.topic == "/uav1/telemetry":
                telemetry_times.append((message.log_time, json.loads(message.data)["t_s"]))
            typed = not channel.metadata["kind"].startswith("foxglove.")
            assert schema is not None
            assert schema.encoding == ("jsonschema" if typed else "protobuf")
    for uav in (1, 2):
        for kind in ("telemetry", "flag", "rover_state", "estimate", "command", "setpoint"):
            assert f"/uav{uav}/{kind}" in topics
        assert f"/uav{uav}/mode_transition" in topics
        assert f"/truth/uav{uav}" in topics and f"/config/uav{uav}" in topics
        assert topics[f"/uav{uav}/setpoint"].metadata == {"kind": "setpoint", "uav_id": str(uav)}
    assert "/truth/rover" in topics
    assert all(
        c.message_encoding == "json"
        for c in topics.values()
        if not c.metadata["kind"].startswith("foxglove.")
    )
    assert metadata["coopland.flight_log"]["clock"] == "sim: emulator time"
    for times in by_topic.values():  # written in time order, topic by topic
        assert times == sorted(times)
    assert all(log_time == round(t * 1e9) for log_time, t in telemetry_times)


def test_reader_gives_back_the_recorded_messages_decoded_in_log_time_order(recorded_log):
    log = FlightLog(recorded_log)
    assert log.complete and log.metadata["clock"] == "sim: emulator time"
    items = list(log.messages())
    assert [i.log_time_ns for i in items] == sorted(i.log_time_ns for i in items)
    setpoints = [i.message for i in items if i.channel.kind == "setpoint"]
    assert setpoints and all(isinstance(s, AttitudeSetpoint) for s in setpoints)
    configs = log.configs()
    assert sorted(configs) == [1, 2] and configs[1].estimator == "truth"
    assert configs[2].pipeline.station.left_m == -4.0


class WithCamera:
    """Gives every cycle a camera frame (a test image), as the vision build's driver will."""

    def __init__(self, pipeline) -> None:
        self.pipeline = pipeline
        self.seq = 0

    def step(self, inputs):
        self.seq += 1
        frame = CameraFrame(inputs.telemetry.t_s, _test_image(self.seq % 5), self.seq)
        return self.pipeline.step(dataclasses.replace(inputs, frame=frame))

    def __getattr__(self, name):
        return getattr(self.pipeline, name)


def test_frames_are_kept_at_the_configured_rate_on_their_own_channel(tmp_path):
    path = tmp_path / "frames.mcap"
    recorder = FlightRecorder(path, clock_description="sim", frame_rate_hz=5.0)
    run = RecordedFastRun(load_scenario(SINGLE_UAV), recorder, "truth")
    for uav in run.uavs:
        new = uav.cycle.new_pipeline
        uav.cycle.new_pipeline = lambda new=new: WithCamera(new())
    run.run()
    recorder.close()
    log = FlightLog(path)
    frames = [i for i in log.messages({"frame"})]
    cycles = [i for i in log.messages({"telemetry"})]
    duration_s = cycles[-1].t_s - cycles[0].t_s
    assert abs(len(frames) - 5.0 * duration_s) <= 2
    assert frames[0].channel.topic == "/uav1/frame"
    assert frames[0].message.image_bgr.shape == (48, 64, 3)
    assert replay(path).identical  # frames go back in, the truth estimator ignores them


def _flight_log_errors(caplog) -> list[logging.LogRecord]:
    return [
        r
        for r in caplog.records
        if r.levelno >= logging.ERROR and r.name.startswith("companion.flight_log")
    ]


def test_an_unwritable_folder_logs_one_error_and_the_flight_lands(tmp_path, caplog):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("a file where the log folder should be")
    with caplog.at_level(logging.ERROR):
        result, recorder = record_run(blocker / "logs" / "run.mcap", SINGLE_UAV)
    assert result.success
    assert not recorder.recording
    errors = _flight_log_errors(caplog)
    assert len(errors) == 1
    assert "flight continues without a log" in errors[0].getMessage()


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs Linux /dev/full")
def test_a_full_disk_at_start_logs_one_error_and_the_flight_lands(caplog):
    with caplog.at_level(logging.ERROR):
        result, recorder = record_run(Path("/dev/full"), SINGLE_UAV)
    assert result.success and not recorder.recording
    errors = _flight_log_errors(caplog)
    assert len(errors) == 1 and "No space left" in errors[0].getMessage()


def test_a_disk_filling_up_mid_flight_stops_the_log_not_the_flight(tmp_path):
    """The file-size limit (RLIMIT_FSIZE) makes writes fail past 120 kB, like a full disk."""
    path = tmp_path / "run.mcap"
    child = subprocess.run(
        [sys.executable, __file__, "fill-disk", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert child.returncode == 0, child.stderr
    assert "landed: True" in child.stdout
    assert child.stderr.count("flight log disabled") == 1, child.stderr
    assert "File too large" in child.stderr
    log = FlightLog(path)  # what made it to disk before the disk "filled" is readable
    assert not log.complete
    report = replay(path)
    assert report.identical and report.setpoints_compared > 50


def test_rotation_at_the_size_cap_gives_self_describing_segments_that_replay_as_one(
    tmp_path, recorded_log
):
    max_bytes = 250_000
    result, recorder = record_run(tmp_path / "long.mcap", max_bytes=max_bytes)
    assert result.success
    paths = recorder.paths
    assert [p.name for p in paths] == [f"long_{i:03d}.mcap" for i in range(len(paths))]
    assert len(paths) >= 3
    for path in paths:
        size = path.stat().st_size
        assert size <= max_bytes + 20_000, (path.name, size)  # the summary may pass the cap
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            assert summary is not None  # each one finished and indexed
            topics = {c.topic for c in summary.channels.values()}
            assert {"/config/uav1", "/config/uav2"} <= topics
            clock = {m.name: m.metadata for m in reader.iter_metadata()}["coopland.flight_log"]
            assert clock["clock"] == "sim: emulator time"
    for path in paths[:-1]:
        assert path.stat().st_size >= max_bytes // 2
    rotated = replay(tmp_path / "long.mcap")
    whole = replay(recorded_log)
    assert rotated.identical
    assert rotated.setpoints_compared == whole.setpoints_compared
    assert len(rotated.log) == len(paths)


# --- logs cut short ----------------------------------------------------------------------


@pytest.mark.parametrize("fraction", [0.05, 0.3, 0.61, 0.97, 0.9995])
def test_a_log_cut_anywhere_opens_and_reads_up_to_the_cut(tmp_path, recorded_log, fraction):
    data = recorded_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    log = FlightLog(cut)
    assert not log.complete
    assert log.metadata["clock"] == "sim: emulator time"
    items = list(log.messages({"setpoint"}))
    whole = sum(1 for _ in FlightLog(recorded_log).messages({"setpoint"}))
    assert len(items) <= whole
    if fraction > 0.5:
        assert len(items) >= 0.3 * whole
    assert log.segments[0].cut_at
    report = replay(cut)
    assert report.identical or report.setpoints_compared == 0
    assert not report.log_complete


def test_a_file_that_is_not_a_log_is_refused_clearly(tmp_path):
    bogus = tmp_path / "notes.mcap"
    bogus.write_text("hello")
    with pytest.raises(LogReadError, match="not an MCAP file"):
        FlightLog(bogus)
    with pytest.raises(LogReadError, match="no such log"):
        FlightLog(tmp_path / "missing.mcap")


# --- plot --------------------------------------------------------------------------------


def test_the_log_plot_renders_to_a_png_of_sane_size(tmp_path, recorded_log):
    from matplotlib.image import imread

    out = render_log_plot(recorded_log, tmp_path / "plots" / "run.png")
    image = imread(out)
    height, width = image.shape[:2]
    assert 600 <= height <= 1200 and 1000 <= width <= 2000
    assert image[..., :3].std() > 0.05  # not a blank canvas


def test_the_plot_also_renders_a_log_without_truth_and_cut_short(tmp_path, recorded_log):
    from matplotlib.image import imread

    data = recorded_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    assert imread(render_log_plot(cut, tmp_path / "cut.png")).shape[0] > 0


def _fill_disk_child(path: str) -> None:
    """Record a landing with the file-size limit at 120 kB (SIGXFSZ ignored: writes fail)."""
    import resource
    import signal

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (120_000, 120_000))
    logging.basicConfig(level=logging.ERROR)
    recorder = FlightRecorder(path, clock_description="sim: emulator time", chunk_size=8_000)
    result, _ = RecordedFastRun(load_scenario(SINGLE_UAV), recorder, "truth").run()
    recorder.close()
    print(f"landed: {result.success}", flush=True)
    os._exit(0)


if __name__ == "__main__":
    if sys.argv[1] == "fill-disk":
        _fill_disk_child(sys.argv[2])
