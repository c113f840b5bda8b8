"""The flight-log commands end to end: ``emulator run --log`` records a vision landing that
the mcap reader opens, ``companion replay`` reproduces it exactly (from the logged detections,
or from every frame with the detector in the loop), a changed controller weight or detector
shows up in the report, and the plot renders."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from companion.flight_log import FlightLog, default_pipeline, replay
from emulator.__main__ import main as emulator_main

REPO = Path(__file__).resolve().parents[1]
VISION = REPO / "scenarios/paper-6a-straight-1mps.toml"  # vision only, lands in about 8 s
STAGE_TOPICS = {
    "/config/uav1",
    "/uav1/telemetry",
    "/uav1/flag",
    "/uav1/frame",
    "/uav1/detection",
    "/uav1/estimate",
    "/uav1/command",
    "/uav1/setpoint",
    "/uav1/mode_transition",
    "/truth/rover",
    "/truth/uav1",
}


def _emulator(*argv: str) -> int:
    with pytest.raises(SystemExit) as exit_info:
        emulator_main(list(argv))
    return int(exit_info.value.code)


@pytest.fixture(scope="module")
def vision_log(tmp_path_factory) -> Path:
    """``emulator run SCENARIO --log`` with the defaults: JPEG frames at 5 Hz, every detection."""
    out = tmp_path_factory.mktemp("cli")
    log = out / "vision.mcap"
    assert _emulator("run", str(VISION), "--log", str(log), "--json", str(out / "r.json")) == 0
    assert json.loads((out / "r.json").read_text())["success"] is True
    return log


@pytest.fixture(scope="module")
def every_frame_log(tmp_path_factory) -> Path:
    """The same run with ``--log-frame-rate all``: every consumed frame, lossless PNG."""
    log = tmp_path_factory.mktemp("cli-all") / "all-frames.mcap"
    assert _emulator("run", str(VISION), "--log", str(log), "--log-frame-rate", "all") == 0
    return log


def test_the_run_log_opens_with_the_mcap_reader_with_valid_json_schemas(vision_log):
    with vision_log.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        metadata = {k: v for m in reader.iter_metadata() for k, v in m.metadata.items()}
        first_payload: dict[str, bytes] = {}
        for _, channel, message in reader.iter_messages():
            first_payload.setdefault(channel.topic, message.data)
    # The typed channels (Foxglove's well-known ones beside them: test_foxglove_schemas.py).
    topics = {
        c.topic: c
        for c in summary.channels.values()
        if not c.metadata["kind"].startswith("foxglove.")
    }
    assert set(topics) == STAGE_TOPICS
    counts = summary.statistics.channel_message_counts
    for topic, channel in topics.items():
        schema = summary.schemas[channel.schema_id]
        assert schema.encoding == "jsonschema" and channel.message_encoding == "json", topic
        document = json.loads(schema.data)
        validator = jsonschema.validators.validator_for(document)
        validator.check_schema(document)
        validator(document).validate(json.loads(first_payload[topic]))
    assert counts[topics["/uav1/setpoint"].id] > 300
    # The camera ran at 30 Hz; the log keeps JPEG frames at 5 Hz but every detection.
    assert counts[topics["/uav1/detection"].id] > 5 * counts[topics["/uav1/frame"].id]
    assert metadata["clock"].startswith("sim:")
    assert (metadata["frame_rate_hz"], metadata["frame_format"]) == ("5.0", "jpeg")


def test_companion_replay_of_a_vision_run_is_identical_and_writes_the_json(tmp_path, vision_log):
    out = tmp_path / "replay.json"
    done = subprocess.run(
        [sys.executable, "-m", "companion", "replay", str(vision_log), "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert "IDENTICAL" in done.stdout
    data = json.loads(out.read_text())
    assert type(data["setpoints_compared"]) is int and data["setpoints_compared"] > 300
    assert type(data["setpoints_max_abs_diff"]) is float and data["setpoints_max_abs_diff"] == 0.0
    assert data["identical"] is True
    assert data["vision_input"] == "detections"
    assert data["uavs"][0]["estimator"] == "vision"


def _with_weights(record, **changes):
    weights = dataclasses.replace(record.pipeline.controller.weights, **changes)
    controller = dataclasses.replace(record.pipeline.controller, weights=weights)
    pipeline = dataclasses.replace(record.pipeline, controller=controller)
    return default_pipeline(dataclasses.replace(record, pipeline=pipeline))


def test_a_changed_controller_weight_shows_up_in_the_difference_report(vision_log):
    scale = FlightLog(vision_log).configs()[1].pipeline.controller.weights.scale_xy
    report = replay(vision_log, pipeline_factory=lambda r: _with_weights(r, scale_xy=1.05 * scale))
    assert not report.identical
    assert report.setpoints_max_abs_diff > 1e-6
    first = report.first_divergence
    assert first is not None and first.what == "setpoint" and first.uav_id == 1
    assert report.field_max_abs_diff["t_s"] == 0.0


def test_replay_exits_1_on_a_forced_frame_replay_of_jpeg_frames_and_2_on_a_bad_log(
    tmp_path, vision_log
):
    from companion.__main__ import main as companion_main

    # JPEG at 5 Hz cannot stand in for the pixels the detector saw: replay says so.
    with pytest.raises(SystemExit) as exit_info:
        companion_main(["replay", str(vision_log), "--vision-input", "frames"])
    assert exit_info.value.code == 1
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a flight log")
    with pytest.raises(SystemExit) as exit_info:
        companion_main(["replay", str(junk)])
    assert exit_info.value.code == 2


class _ShiftedDetector:
    """The recorded run's detector, a quarter pixel off: a 'changed detector' build."""

    def __init__(self, inner) -> None:
        self.inner = inner

    def detect(self, frame):
        found = self.inner.detect(frame)
        if found.pixel_xy is None:
            return found
        u, v = found.pixel_xy
        return dataclasses.replace(found, pixel_xy=(u + 0.25, v))


def _shifted_detector_pipeline(record):
    pipeline = default_pipeline(record)
    pipeline.estimator.detector = _ShiftedDetector(pipeline.estimator.detector)
    return pipeline


def test_a_log_of_every_frame_replays_identically_with_the_detector_in_the_loop(every_frame_log):
    report = replay(every_frame_log)
    assert report.vision_input == "frames"
    assert report.identical and report.setpoints_compared > 300
    changed = replay(every_frame_log, pipeline_factory=_shifted_detector_pipeline)
    assert not changed.identical and changed.setpoints_max_abs_diff > 0.0
    # From the logged detections the detector is not run, so its change cannot show.
    from_detections = replay(
        every_frame_log, pipeline_factory=_shifted_detector_pipeline, vision_input="detections"
    )
    assert from_detections.identical


def test_the_replay_plot_renders_a_full_figure(tmp_path, vision_log):
    from matplotlib.image import imread

    png = tmp_path / "plot" / "vision.png"
    done = subprocess.run(
        [sys.executable, "-m", "companion", "replay", str(vision_log), "--plot", str(png)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert png.stat().st_size > 50_000
    image = imread(png)
    height, width = image.shape[:2]
    assert height > 500 and width > 800
    pixels = image[..., :3].reshape(-1, 3)
    not_white = np.any(pixels < 0.95, axis=1).mean()
    assert 0.03 < not_white < 0.9  # lines and text drawn, not a blank or solid image
    assert len(np.unique((pixels * 255).astype(np.uint8), axis=0)) > 50  # several colours


def test_an_unwritable_log_folder_is_reported_and_the_run_still_lands(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("where the log folder should be")
    out = tmp_path / "result.json"
    code = _emulator(
        "run", str(VISION), "--log", str(blocker / "logs" / "run.mcap"), "--json", str(out)
    )
    assert code == 2  # not 0: the log asked for is missing (the landing is in the JSON)
    assert json.loads(out.read_text())["success"] is True
    assert "was not recorded" in capsys.readouterr().err


# --- the on-vehicle service records its own flight ----------------------------------------


def _service_config(tmp_path: Path, port: int) -> Path:
    from test_companion_service import config_data

    from emulator.hil_runner import toml_text

    data = config_data(port)
    data["log"] = {"folder": "logs", "frame_rate_hz": 5}
    path = tmp_path / "companion.toml"
    path.write_text(toml_text(data))
    return path


def test_the_log_section_is_validated_naming_its_keys(tmp_path):
    from test_companion_service import config_data

    from companion.service.config import ConfigError, parse_service_config

    good = config_data(14540)
    good["log"] = {"folder": "flights", "frame_rate_hz": "all", "max_size_mb": 50}
    settings = parse_service_config(good, "c.toml", tmp_path).log
    assert settings.folder == tmp_path / "flights"
    assert settings.frame_rate_hz is None and settings.max_size_mb == 50.0
    assert parse_service_config(config_data(14540), "c.toml", tmp_path).log.folder is None
    bad = config_data(14540)
    bad["log"] = {"folder": "f", "frame_rate_hz": "some", "max_size_mb": -1, "size": 3}
    with pytest.raises(ConfigError) as err:
        parse_service_config(bad, "c.toml", tmp_path)
    text = "\n".join(err.value.errors)
    for key in ("log.frame_rate_hz", "log.max_size_mb", "log.size"):
        assert f"c.toml: key '{key}'" in text


@pytest.mark.asyncio
@pytest.mark.timeout(90)
async def test_a_companion_killed_with_sigkill_mid_flight_leaves_a_log_that_replays(tmp_path):
    """``companion run`` with a [log] flies an emulated PX4 over MAVSDK; SIGKILL after 150
    setpoints; the log opens, states its clock and replays identically up to the kill."""
    import asyncio
    import os
    import signal

    from test_companion_service import POSCTL, free_port, pilot_engages, vehicle_at

    port = free_port()
    config = _service_config(tmp_path, port)
    async with vehicle_at(port, 10.0, start_mode=POSCTL) as vehicle:
        child = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "companion", "run", "--config", str(config),
            stdout=asyncio.subprocess.DEVNULL,
            stderr=asyncio.subprocess.PIPE,
        )  # fmt: skip
        try:
            await pilot_engages(vehicle, 40.0)
            # PX4's heartbeat (1 Hz) tells the companion it is engaged: from then on every
            # setpoint the vehicle gets is a logged pipeline cycle.
            await asyncio.sleep(1.2)
            engaged_at = vehicle.stats.setpoints
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 60
            while vehicle.stats.setpoints < engaged_at + 150 and child.returncode is None:
                assert loop.time() < deadline, "the companion never flew"
                await asyncio.sleep(0.02)
            sent_before_kill = vehicle.stats.setpoints - engaged_at
            os.kill(child.pid, signal.SIGKILL)
            await child.wait()
        finally:
            if child.returncode is None:
                child.kill()
                await child.wait()
        assert child.returncode == -signal.SIGKILL, (await child.stderr.read()).decode()
    (log_path,) = sorted((tmp_path / "logs").glob("uav1_*.mcap"))
    log = FlightLog(log_path)
    assert not log.complete and log.metadata["clock"].startswith("monotonic:")
    logged = list(log.messages({"setpoint"}))
    print(f"SIGKILL after {sent_before_kill} setpoints at the vehicle: {len(logged)} logged")
    # Flushed every 0.2 s at 50 Hz: at most ~10 cycles (plus one chunk) are lost; the
    # log also holds the cycles flown before the heartbeat reached the test (<= 1.2 s).
    assert sent_before_kill - 25 <= len(logged) <= sent_before_kill + 5 + 60
    report = replay(log_path)
    assert report.identical and report.setpoints_compared == len(logged)


@pytest.mark.asyncio
@pytest.mark.timeout(60)
async def test_a_service_stopped_cleanly_finishes_its_log_which_replays_identically(tmp_path):
    import asyncio

    from test_companion_service import POSCTL, free_port, pilot_engages, vehicle_at

    from companion.offboard.mavsdk_link import MavsdkVehicleLink
    from companion.service.config import load_service_config
    from companion.service.flight_service import FlightService, service_clock

    port = free_port()
    config = load_service_config(_service_config(tmp_path, port))
    stop = asyncio.Event()
    async with vehicle_at(port, 10.0, start_mode=POSCTL) as vehicle:

        async def stop_once_flying() -> None:
            await pilot_engages(vehicle)
            # Counted from the engagement: the priming stream before it is not the pipeline's
            # (on a loaded machine it was half of the first 100, and the log held 49 to replay).
            engaged_at = vehicle.stats.setpoints
            while vehicle.stats.setpoints - engaged_at < 100:
                await asyncio.sleep(0.05)
            stop.set()

        stopper = asyncio.create_task(stop_once_flying())
        clock = service_clock()
        link = MavsdkVehicleLink(config.vehicle.connection_url, expected_system_id=1, clock=clock)
        service = FlightService(config, link, rover=None, clock=clock)
        try:
            status = await asyncio.wait_for(service.run(stop), 40.0)
        finally:
            await link.close()
        await stopper
    assert status == 0
    assert service.recorder is not None and not service.recorder.recording  # closed
    (log_path,) = service.recorder.paths
    log = FlightLog(log_path)
    assert log.complete and log.configs()[1].estimator == "truth"
    # PX4's clock (the emulated PX4's SYSTEM_TIME at 1 Hz, through MAVSDK): what lines it up
    # with the autopilot's .ulg (companion ulog --align).
    readings = [m.message for m in log.messages({"autopilot_time"})]
    assert readings and all(r.source == "SYSTEM_TIME" for r in readings)
    assert all(m.channel.topic == "/uav1/autopilot_time" for m in log.messages({"autopilot_time"}))
    with open(log_path, "rb") as f:  # the map: GPS_GLOBAL_ORIGIN from the autopilot
        fixes = [m for _, c, m in make_reader(f).iter_messages() if c.topic == "/uav1/location"]
    assert fixes
    report = replay(log_path)
    assert report.identical and report.setpoints_compared >= 50
