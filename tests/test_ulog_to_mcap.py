"""PX4's own logs (the real ULogs in ../shared/data/px4-ulog/) converted to MCAP: every value of
every converted topic equals pyulog's, decoded from the file's own schemas by mcap's protobuf
decoder (not the project's code); the well-known frames agree with PX4's NED state; and
--align moves the log onto a companion log's clock."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from pyulog import ULog
from scipy.spatial.transform import Rotation

from companion.flight_log import FlightRecorder
from companion.flight_log.ulog_protobuf import chars_to_text, is_padding
from companion.flight_log.ulog_to_mcap import UlogConvertError, convert, topic_name
from companion.messages import AutopilotTime

# The workspace's shared/ (beside the repository or its worktrees) when it is there; else the
# copy of the same logs this repository carries (tests/data/px4-ulog, pyulog's BSD-3 licence).
DATA = next(
    (
        p / "shared/data/px4-ulog"
        for p in Path(__file__).resolve().parents[1].parents
        if (p / "shared/data/px4-ulog").is_dir()
    ),
    Path(__file__).resolve().parent / "data/px4-ulog",
)
LOGS = sorted(DATA.glob("*.ulg"))
assert len(LOGS) == 5, f"the five real PX4 logs, in {DATA}"
_STEP = re.compile(r"([A-Za-z_0-9]+)(?:\[(\d+)\])?")


def _decoded(path: Path) -> dict[str, list]:
    out: dict[str, list] = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, proto in reader.iter_decoded_messages(log_time_order=False):
            out[channel.topic].append((message.log_time, proto))
    return out


def _value(proto, column: str):
    """pyulog's flattened column name (``esc[3].esc_rpm``, ``q[0]``) looked up in a message."""
    node = proto
    for part in column.split("."):
        name, index = _STEP.fullmatch(part).groups()
        node = getattr(node, name)
        if index is not None:
            node = node[int(index)]
    return node


def _char_arrays(fields, prefix=""):
    """Flattened names of the char arrays of a format (compared as text)."""
    return {prefix + name for type_name, size, name in fields if type_name == "char" and size > 0}


def test_there_are_real_px4_logs_to_check():
    assert len(LOGS) == 5


@pytest.mark.parametrize("ulog_path", LOGS, ids=[p.stem for p in LOGS])
def test_every_value_of_every_topic_matches_pyulog(ulog_path, tmp_path):
    out = tmp_path / "px4.mcap"
    result = convert(ulog_path, out)
    ulog = ULog(str(ulog_path))
    decoded = _decoded(out)
    assert result.topics == len(ulog.data_list)
    compared = 0
    for data in ulog.data_list:
        messages = decoded[topic_name(data.name, data.multi_id)]
        times = data.data["timestamp"]
        assert [t for t, _ in messages] == [int(t) * 1000 for t in times]
        chars = _char_arrays(ulog.message_formats[data.name].fields)
        for column, values in data.data.items():
            if any(is_padding(part) for part in column.split(".")):
                continue
            base = column.split("[")[0]
            if base in chars:
                if column.endswith("[0]"):
                    size = sum(1 for c in data.data if c.startswith(base + "["))
                    for i, (_, proto) in enumerate(messages):
                        codes = [int(data.data[f"{base}[{k}]"][i]) for k in range(size)]
                        assert getattr(proto, base) == chars_to_text(codes)
                continue
            for value, (_, proto) in zip(values.tolist(), messages, strict=True):
                got = _value(proto, column)
                if isinstance(value, float) and math.isnan(value):
                    assert math.isnan(got), (data.name, column)
                else:
                    assert got == value, (data.name, column, got, value)
                compared += 1
    assert compared > 10_000


@pytest.mark.parametrize(
    "ulog_path", [p for p in LOGS if p.stem == "sample_px4_events"], ids=["sitl"]
)
def test_the_px4_pose_is_the_companions_world_enu_and_body_flu(ulog_path, tmp_path):
    out = tmp_path / "px4.mcap"
    result = convert(ulog_path, out, uav_id=2)
    assert set(result.well_known) == {
        "foxglove.FrameTransform",
        "foxglove.LocationFix",
        "foxglove.Log",
    }
    ulog = ULog(str(ulog_path))
    att = next(d for d in ulog.data_list if d.name == "vehicle_attitude").data
    pos = next(d for d in ulog.data_list if d.name == "vehicle_local_position").data
    transforms = _decoded(out)["/tf/uav2/px4"]
    assert len(transforms) > 100
    for log_time, tf in transforms[:: max(1, len(transforms) // 50)]:
        t_us = log_time // 1000
        i = int(np.searchsorted(att["timestamp"], t_us))
        k = int(np.searchsorted(pos["timestamp"], t_us, side="right")) - 1
        assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "uav2/px4")
        north, east, down = (float(pos[a][k]) for a in "xyz")
        assert (tf.translation.x, tf.translation.y, tf.translation.z) == (east, north, -down)
        w, x, y, z = (float(att[f"q[{j}]"][i]) for j in range(4))
        r_ned_frd = Rotation.from_quat([x, y, z, w]).as_matrix()
        r_enu_flu = Rotation.from_quat(
            [tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w]
        ).as_matrix()
        ned_to_enu = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
        # Nose (FRD x = FLU x) and the right wing (FRD y = −FLU y), seen in both world frames.
        assert np.allclose(ned_to_enu @ r_ned_frd[:, 0], r_enu_flu[:, 0], atol=1e-6)
        assert np.allclose(ned_to_enu @ r_ned_frd[:, 1], -r_enu_flu[:, 1], atol=1e-6)
    lines = [p.message for _, p in _decoded(out)["/px4/log"]]
    assert [m.message for m in ulog.logged_messages] == lines[: len(ulog.logged_messages)]


def _companion_log(path: Path, offset_s: float, boot_start_us: int) -> None:
    """A companion log whose PX4 clock readings say: companion t = PX4 boot time + offset_s."""
    recorder = FlightRecorder(path, clock_description="monotonic: test")
    for k in range(20):
        boot_us = boot_start_us + k * 1_000_000
        jitter_s = 0.0005 * (k % 3)  # link latency: the median sees through it
        t_s = boot_us * 1e-6 + offset_s + jitter_s
        recorder.record_autopilot_time(1, AutopilotTime(t_s, boot_us, 0, "SYSTEM_TIME"))
    recorder.close()


def test_align_moves_px4_onto_the_companion_clock_and_drops_what_came_before_it(tmp_path):
    ulog_path = DATA / "sample_log_small.ulg"
    ulog = ULog(str(ulog_path))
    start_us = ulog.start_timestamp
    companion = tmp_path / "uav1.mcap"
    # The companion started 3 s after PX4's logger (mid-flight): that PX4 time is its t = 0.
    offset_s = -(start_us * 1e-6 + 3.0)
    _companion_log(companion, offset_s, start_us + 4_000_000)
    out = tmp_path / "aligned.mcap"
    result = convert(ulog_path, out, align_with=companion)
    assert result.readings == 20
    # The median reading: 0.5 ms of link latency on top of the true offset.
    assert result.offset_ns == round((offset_s + 0.0005) * 1e9)
    plain = convert(ulog_path, tmp_path / "plain.mcap")
    assert result.dropped_before_start > 0
    assert result.messages + result.dropped_before_start == plain.messages
    aligned = _decoded(out)["/px4/vehicle_attitude"]
    raw = next(d for d in ulog.data_list if d.name == "vehicle_attitude").data["timestamp"]
    kept = [int(t) * 1000 + result.offset_ns for t in raw if int(t) * 1000 + result.offset_ns >= 0]
    assert [t for t, _ in aligned] == kept
    with open(out, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["coopland.ulog"]["clock"].startswith("aligned")
    assert meta["px4.initial_parameters"]  # PX4's parameters travel with the log


def test_align_refuses_a_companion_log_without_px4_time(tmp_path):
    companion = tmp_path / "old.mcap"
    FlightRecorder(companion, clock_description="monotonic: test").close()
    with pytest.raises(UlogConvertError, match="autopilot_time"):
        convert(DATA / "sample_appended_multiple.ulg", tmp_path / "x.mcap", align_with=companion)


def test_the_command_converts_and_says_so(tmp_path):
    out = tmp_path / "small.mcap"
    done = subprocess.run(
        [sys.executable, "-m", "companion", "ulog", str(DATA / "sample_appended_multiple.ulg"),
         "-o", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "20 PX4 topics" in done.stdout and out.exists()
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"not a ulog")
    done = subprocess.run(
        [sys.executable, "-m", "companion", "ulog", str(bad)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2 and "not a readable ULog" in done.stderr
