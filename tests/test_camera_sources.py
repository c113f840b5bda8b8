"""Camera sources: config validation, video files, image folders, live capture, open errors.

Everything runs through real OpenCV: videos are written with cv2.VideoWriter
(MJPG in .avi) and read back through cv2.VideoCapture; folders hold real PNGs.
Each async test ends by checking that no task and no thread outlived it.
"""

import asyncio
import re
import threading
import time
import tomllib

import cv2
import numpy as np
import pytest

from companion.sensing.camera_source import (
    CameraConfig,
    CameraConfigError,
    CameraOpenError,
    CameraState,
    open_camera,
)
from companion.sensing.emulator_stream import EmulatorStreamSource
from companion.sensing.image_folder import ImageFolderSource
from companion.sensing.opencv_capture import (
    CaptureSpec,
    GStreamerCapture,
    OpenCVCapture,
    V4l2Capture,
    VideoFileCapture,
)

W, H = 64, 48


def _level(i):
    return 10 + 20 * i  # a distinct grey per frame, far apart enough to survive MJPG


def _write_video(path, frames, fps):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (W, H))
    assert writer.isOpened()
    for i in range(frames):
        writer.write(np.full((H, W, 3), _level(i), np.uint8))
    writer.release()
    return path


def _write_png(path, level):
    assert cv2.imwrite(str(path), np.full((H, W, 3), level, np.uint8))


def _gray(frame):
    return float(frame.image_bgr.mean())


async def _read_all(camera, timeout_s=1.0):
    frames = []
    while (frame := await camera.read(timeout_s)) is not None:
        frames.append(frame)
    return frames


def _assert_nothing_left(threads_before):
    assert asyncio.all_tasks() == {asyncio.current_task()}
    assert set(threading.enumerate()) == threads_before


# --- config -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("toml", "cls"),
    [
        ('kind = "v4l2"\ndevice = "/dev/video0"', V4l2Capture),
        (
            'kind = "gstreamer"\npipeline = "libcamerasrc ! video/x-raw,width=640,height=480 '
            '! videoconvert ! appsink"',
            GStreamerCapture,
        ),
        ('kind = "file"\npath = "flight.mp4"', VideoFileCapture),
        ('kind = "folder"\npath = "frames/"\nrate_hz = 30', ImageFolderSource),
        ('kind = "emulator-stream"\nhost = "127.0.0.1"\nport = 5600', EmulatorStreamSource),
    ],
)
def test_each_documented_camera_table_selects_its_backend(toml, cls):
    config = CameraConfig.from_table(tomllib.loads(f"[camera]\n{toml}")["camera"])
    source = open_camera(config)
    assert type(source) is cls
    assert source.state is CameraState.CLOSED


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ({"kind": "webcam"}, "camera.kind"),
        ({"device": "/dev/video0"}, "camera.kind"),
        ({"kind": "v4l2", "devise": "/dev/video0"}, "camera.devise"),
        ({"kind": "v4l2"}, "camera.device"),
        ({"kind": "file", "path": "a.mp4", "pipeline": "x ! appsink"}, "camera.pipeline"),
        ({"kind": "gstreamer", "pipeline": "videotestsrc ! autovideosink"}, "camera.pipeline"),
        ({"kind": "emulator-stream", "port": 70000}, "camera.port"),
        ({"kind": "emulator-stream", "port": True}, "camera.port"),
        ({"kind": "emulator-stream", "host": ""}, "camera.host"),
        ({"kind": "emulator-stream", "reconnect_max_s": 0.01}, "camera.reconnect_max_s"),
        ({"kind": "folder", "path": "f", "rate_hz": -1}, "camera.rate_hz"),
        ({"kind": "folder", "path": "f", "rate_hz": float("nan")}, "camera.rate_hz"),
        ({"kind": "folder", "path": "f", "loop": "yes"}, "camera.loop"),
        ({"kind": "folder", "path": "f", "filename_time_unit": "min"}, "camera.filename_time_unit"),
        ({"kind": "v4l2", "device": "0", "fourcc": "MJPEG"}, "camera.fourcc"),
        ({"kind": "v4l2", "device": "0", "width_px": 0}, "camera.width_px"),
        ({"kind": "v4l2", "device": "0", "open_timeout_s": 0}, "camera.open_timeout_s"),
    ],
)
def test_an_invalid_camera_table_is_refused_naming_the_key(table, key):
    with pytest.raises(CameraConfigError) as caught:
        CameraConfig.from_table(table)
    assert caught.value.key == key
    assert f"key '{key}'" in str(caught.value)


def test_open_camera_validates_a_config_built_in_code():
    with pytest.raises(CameraConfigError, match=r"camera\.rate_hz"):
        open_camera(CameraConfig(kind="emulator-stream", rate_hz=30.0))


# --- video files ------------------------------------------------------------------


@pytest.mark.asyncio
async def test_video_file_frames_come_back_in_order_with_the_files_timestamps(tmp_path):
    threads = set(threading.enumerate())
    video = _write_video(tmp_path / "flight.avi", frames=12, fps=25.0)
    async with open_camera(CameraConfig(kind="file", path=str(video), realtime=False)) as cam:
        assert cam.state is CameraState.OPENING
        frames = await _read_all(cam, timeout_s=0.3)
        assert [f.seq for f in frames] == list(range(12))
        assert [f.t_s for f in frames] == pytest.approx([i / 25.0 for i in range(12)], abs=1e-9)
        assert [_gray(f) for f in frames] == pytest.approx([_level(i) for i in range(12)], abs=3)
        assert cam.frames_received == 12
        assert cam.state is CameraState.NO_FRAMES
        assert "end of video file" in cam.state_reason and "12 frames" in cam.state_reason
    assert cam.state is CameraState.CLOSED
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_end_of_file_returns_none_after_the_timeout_instead_of_hanging(tmp_path):
    threads = set(threading.enumerate())
    video = _write_video(tmp_path / "short.avi", frames=2, fps=25.0)
    async with open_camera(CameraConfig(kind="file", path=str(video), realtime=False)) as cam:
        assert len(await _read_all(cam, timeout_s=0.5)) == 2
        for _ in range(3):
            start = time.monotonic()
            assert await cam.read(0.2) is None
            assert 0.15 <= time.monotonic() - start < 1.0
        assert cam.state is CameraState.NO_FRAMES
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_rate_hz_replaces_the_files_timestamps(tmp_path):
    threads = set(threading.enumerate())
    video = _write_video(tmp_path / "flight.avi", frames=5, fps=25.0)
    config = CameraConfig(kind="file", path=str(video), rate_hz=10.0, realtime=False)
    async with open_camera(config) as cam:
        frames = await _read_all(cam, timeout_s=0.3)
    assert [f.t_s for f in frames] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_a_looping_file_keeps_its_timeline_rising(tmp_path):
    threads = set(threading.enumerate())
    video = _write_video(tmp_path / "loop.avi", frames=4, fps=25.0)
    config = CameraConfig(kind="file", path=str(video), loop=True, realtime=False)
    async with open_camera(config) as cam:
        frames = [await cam.read(1.0) for _ in range(10)]
    assert all(f is not None for f in frames)
    assert [f.seq for f in frames] == list(range(10))
    assert [f.t_s for f in frames] == pytest.approx([i * 0.04 for i in range(10)], abs=1e-9)
    assert [_gray(f) for f in frames] == pytest.approx([_level(i % 4) for i in range(10)], abs=3)
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_a_realtime_file_is_released_at_its_recorded_pace(tmp_path):
    threads = set(threading.enumerate())
    video = _write_video(tmp_path / "paced.avi", frames=6, fps=25.0)
    async with open_camera(CameraConfig(kind="file", path=str(video))) as cam:
        arrivals = []
        for _ in range(6):
            assert await cam.read(1.0) is not None
            arrivals.append(time.monotonic())
    gaps = np.diff(arrivals)
    assert arrivals[-1] - arrivals[0] >= 5 * 0.04 - 0.005
    assert gaps.min() >= 0.03
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_a_missing_video_file_raises_an_open_error_naming_it(tmp_path):
    threads = set(threading.enumerate())
    missing = tmp_path / "nope.mp4"
    cam = open_camera(CameraConfig(kind="file", path=str(missing)))
    with pytest.raises(CameraOpenError) as caught:
        await cam.open()
    assert str(missing) in str(caught.value) and "no such file" in str(caught.value)
    assert cam.state is CameraState.FAILED
    await cam.close()
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_a_file_opencv_cannot_decode_raises_an_open_error_naming_it(tmp_path):
    threads = set(threading.enumerate())
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"this is not a video" * 100)
    cam = open_camera(CameraConfig(kind="file", path=str(junk)))
    with pytest.raises(CameraOpenError, match=re.escape(str(junk))):
        await cam.open()
    await cam.close()
    _assert_nothing_left(threads)


# --- live devices -------------------------------------------------------------------


@pytest.mark.asyncio
@pytest.mark.parametrize("device", ["/dev/video99", "57"])
async def test_a_missing_v4l2_device_raises_an_open_error_naming_it(device):
    threads = set(threading.enumerate())
    cam = open_camera(CameraConfig(kind="v4l2", device=device, open_timeout_s=3.0))
    with pytest.raises(CameraOpenError) as caught:
        await cam.open()
    assert f"v4l2 device '{device}'" in str(caught.value)
    assert caught.value.source == f"v4l2 device '{device}'"
    await cam.close()
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_gstreamer_opens_only_if_this_opencv_build_has_it():
    threads = set(threading.enumerate())
    built = re.search(r"GStreamer:\s+(\S+)", cv2.getBuildInformation())
    has_gstreamer = built is not None and built.group(1) == "YES"
    pipeline = (
        "videotestsrc num-buffers=3 ! video/x-raw,width=64,height=48 ! videoconvert ! appsink"
    )
    cam = open_camera(CameraConfig(kind="gstreamer", pipeline=pipeline))
    if has_gstreamer:
        async with cam:
            frame = await cam.read(5.0)
            assert frame is not None and frame.image_bgr.shape == (48, 64, 3)
    else:
        with pytest.raises(CameraOpenError) as caught:
            await cam.open()
        assert "no GStreamer support" in str(caught.value)
        assert pipeline in str(caught.value)
        assert cam.state is CameraState.FAILED and "GStreamer" in cam.state_reason
        await cam.close()
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_live_capture_stamps_grab_time_keeps_the_newest_and_reports_silence(tmp_path):
    """A video file opened the live way stands in for a device that delivers 8 frames, then stops.

    Same class and thread as V4L2/GStreamer, real cv2.VideoCapture underneath.
    """
    threads = set(threading.enumerate())
    video = _write_video(tmp_path / "device.avi", frames=8, fps=25.0)
    offset = 1000.0
    spec = CaptureSpec(description="test device", target=str(video), api=cv2.CAP_FFMPEG, live=True)
    before = time.monotonic() + offset
    async with OpenCVCapture(spec, clock=lambda: time.monotonic() + offset) as cam:
        await asyncio.sleep(0.3)  # a slow reader: the capture thread has grabbed all 8 by now
        frame = await cam.read(1.0)
        after = time.monotonic() + offset
        assert frame is not None
        assert frame.seq == 7 and _gray(frame) == pytest.approx(_level(7), abs=3)
        assert before <= frame.t_s <= after - 0.25  # stamped at grab time, not read time
        assert cam.frames_dropped == 7
        start = time.monotonic()
        assert await cam.read(0.2) is None
        assert time.monotonic() - start < 1.0
        assert cam.state is CameraState.NO_FRAMES
        assert "stopped delivering" in cam.state_reason
    _assert_nothing_left(threads)


# --- image folders ----------------------------------------------------------------


@pytest.mark.asyncio
async def test_folder_images_play_in_natural_name_order_at_rate_hz(tmp_path):
    threads = set(threading.enumerate())
    order = [3, 10, 1, 7, 2, 9, 4, 8, 6, 5]
    for n in order:  # written out of order; "frame_10" must come after "frame_9"
        _write_png(tmp_path / f"frame_{n}.png", _level(n))
    (tmp_path / "notes.txt").write_text("not an image")
    config = CameraConfig(kind="folder", path=str(tmp_path), rate_hz=20.0)
    opened = time.monotonic()
    async with open_camera(config) as cam:
        arrivals, frames = [], []
        for _ in range(10):
            frame = await cam.read(1.0)
            assert frame is not None
            frames.append(frame)
            arrivals.append(time.monotonic())
        assert await cam.read(0.1) is None
        assert cam.state is CameraState.NO_FRAMES and "end of image folder" in cam.state_reason
    assert [_gray(f) for f in frames] == [_level(n) for n in range(1, 11)]
    assert [f.seq for f in frames] == list(range(10))
    assert [f.t_s for f in frames] == pytest.approx([i / 20.0 for i in range(10)])
    # Paced, not a burst: frame i comes i periods after the start at the earliest. Only that
    # bound holds on a loaded machine: a late read shortens the gap after it (CI once saw
    # 36 ms between two frames of a 50 ms schedule, each on time or late).
    earliest = opened + 0.05 * np.arange(10) - 0.005
    assert np.all(np.array(arrivals) >= earliest)
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_folder_without_rate_takes_capture_times_from_file_names(tmp_path):
    threads = set(threading.enumerate())
    # By name "1000" sorts before "999"; by time 999 ms comes first.
    for name, level in [("1000", 60), ("999", 30), ("1100", 90)]:
        _write_png(tmp_path / f"{name}.png", level)
    config = CameraConfig(
        kind="folder", path=str(tmp_path), filename_time_unit="ms", realtime=False, loop=True
    )
    async with open_camera(config) as cam:
        frames = [await cam.read(1.0) for _ in range(5)]
    assert [_gray(f) for f in frames] == [30, 60, 90, 30, 60]
    # each loop pass starts one median period (50.5 ms) after the last frame
    assert [f.t_s for f in frames] == pytest.approx([0.999, 1.0, 1.1, 1.1505, 1.1515])
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_an_undecodable_image_is_skipped_and_counted(tmp_path):
    threads = set(threading.enumerate())
    _write_png(tmp_path / "a_1.png", 40)
    (tmp_path / "a_2.png").write_bytes(b"\x89PNG broken")
    _write_png(tmp_path / "a_3.png", 80)
    config = CameraConfig(kind="folder", path=str(tmp_path), rate_hz=50.0, realtime=False)
    async with open_camera(config) as cam:
        frames = await _read_all(cam, timeout_s=0.2)
        assert cam.frames_dropped == 1
    assert [(f.seq, _gray(f)) for f in frames] == [(0, 40), (2, 80)]
    _assert_nothing_left(threads)


@pytest.mark.asyncio
@pytest.mark.parametrize(
    ("files", "rate_hz", "message"),
    [
        (None, 10.0, "no such directory"),
        ([], 10.0, "no images"),
        (["left.png", "right.png"], None, "'left.png' has no number"),
        (["a_5.png", "b_5.png"], None, "same capture time"),
    ],
)
async def test_a_folder_that_cannot_play_raises_an_open_error_naming_it(
    tmp_path, files, rate_hz, message
):
    threads = set(threading.enumerate())
    folder = tmp_path / "frames"
    if files is not None:
        folder.mkdir()
        for name in files:
            _write_png(folder / name, 50)
    cam = open_camera(CameraConfig(kind="folder", path=str(folder), rate_hz=rate_hz))
    with pytest.raises(CameraOpenError) as caught:
        await cam.open()
    assert f"image folder '{folder}'" in str(caught.value) and message in str(caught.value)
    await cam.close()
    _assert_nothing_left(threads)


# --- the interface's own rules ------------------------------------------------------


@pytest.mark.asyncio
async def test_misuse_is_refused_and_close_is_idempotent(tmp_path):
    threads = set(threading.enumerate())
    _write_png(tmp_path / "1.png", 50)
    cam = open_camera(CameraConfig(kind="folder", path=str(tmp_path), rate_hz=5.0))
    with pytest.raises(RuntimeError, match="not open"):
        await cam.read(0.1)
    await cam.open()
    with pytest.raises(RuntimeError, match="twice"):
        await cam.open()
    with pytest.raises(ValueError, match="timeout_s"):
        await cam.read(-1.0)
    await cam.close()
    await cam.close()
    assert cam.state is CameraState.CLOSED
    with pytest.raises(RuntimeError, match="not open"):
        await cam.read(0.1)
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_close_wakes_a_read_waiting_in_another_task(tmp_path):
    threads = set(threading.enumerate())
    video = _write_video(tmp_path / "one.avi", frames=1, fps=25.0)
    cam = open_camera(CameraConfig(kind="file", path=str(video), realtime=False))
    await cam.open()
    assert await cam.read(1.0) is not None
    waiting = asyncio.create_task(cam.read(30.0))
    await asyncio.sleep(0.05)
    start = time.monotonic()
    await cam.close()
    assert await asyncio.wait_for(waiting, 1.0) is None
    assert time.monotonic() - start < 1.0
    _assert_nothing_left(threads)
