"""The hil camera stream: emulator server and companion client on 127.0.0.1.

Real sockets, real JPEG encode/decode, the companion's real ``emulator-stream``
backend. Each test ends by checking that no task and no thread outlived it.
"""

import asyncio
import socket
import struct
import threading
import time
import tracemalloc

import cv2
import numpy as np
import pytest

from companion.messages import CameraFrame
from companion.sensing.camera_source import CameraConfig, CameraState, open_camera
from companion.sensing.camera_wire import HEADER, MAGIC, VERSION, encode_frame_message
from emulator.camera_stream import CameraStreamServer
from emulator.loopback_ports import free_tcp_port

LOOPBACK = "127.0.0.1"


def _scene(w=640, h=480, shift=0):
    """A smooth gradient with a red square: what the renderer draws, roughly."""
    x = np.linspace(0, 255, w, dtype=np.float32)
    y = np.linspace(0, 255, h, dtype=np.float32)[:, None]
    image = np.dstack([np.broadcast_to(x, (h, w)), np.broadcast_to(y, (h, w)), (x + y) / 2])
    image = image.astype(np.uint8)
    cv2.rectangle(image, (200 + shift, 150), (320 + shift, 270), (0, 0, 255), -1)
    return image


def _client_config(port, **kw):
    return CameraConfig(
        kind="emulator-stream",
        host=LOOPBACK,
        port=port,
        reconnect_min_s=0.02,
        reconnect_max_s=0.1,
        **kw,
    )


async def _until(condition, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "condition not met in time"
        await asyncio.sleep(0.005)


def _free_port() -> int:
    return free_tcp_port()


async def _stalled_client(port):
    """A plain socket with a tiny receive buffer that nobody reads: a stuck companion."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.setblocking(False)
    await asyncio.get_running_loop().sock_connect(sock, (LOOPBACK, port))
    return sock


def _assert_nothing_left(threads_before):
    assert asyncio.all_tasks() == {asyncio.current_task()}
    assert set(threading.enumerate()) == threads_before


def test_message_layout_is_the_documented_one():
    frame = CameraFrame(t_s=12.5, image_bgr=_scene(64, 48), seq=300)
    message = encode_frame_message(frame, jpeg_quality=90)
    (length,) = struct.unpack(">I", message[:4])
    assert length == len(message) - 4
    assert HEADER.size == 28
    assert message[4:8] == MAGIC == b"CLCF"
    assert message[8] == VERSION == 1 and message[9] == 1  # version, JPEG
    assert struct.unpack(">H", message[10:12]) == (0,)
    assert struct.unpack(">Q", message[12:20]) == (300,)
    assert struct.unpack(">d", message[20:28]) == (12.5,)
    assert struct.unpack(">HH", message[28:32]) == (64, 48)
    assert message[32:34] == b"\xff\xd8"  # a JPEG file follows


@pytest.mark.asyncio
async def test_frames_arrive_with_exact_capture_time_seq_and_recognisable_content():
    threads = set(threading.enumerate())
    times = [1e-9, 12.345678901234567, 1_700_000_000.123456789, 0.1 + 0.2]
    async with (
        CameraStreamServer(LOOPBACK, 0, jpeg_quality=90) as server,
        open_camera(_client_config(server.port)) as cam,
    ):
        await _until(lambda: server.client_count == 1)
        for i, t_s in enumerate(times):
            sent = _scene(shift=10 * i)
            server.publish(CameraFrame(t_s=t_s, image_bgr=sent, seq=41 + i))
            got = await cam.read(2.0)
            assert got is not None
            assert got.t_s == t_s  # bit for bit, not approximately
            assert got.seq == 41 + i
            assert got.image_bgr.shape == sent.shape and got.image_bgr.dtype == np.uint8
            assert cv2.PSNR(got.image_bgr, sent) > 35.0
            square = got.image_bgr[160:260, 210 + 10 * i : 310 + 10 * i]
            assert np.abs(square.astype(int) - (0, 0, 255)).max() <= 12
        assert cam.state is CameraState.STREAMING
        assert cam.frames_received == len(times)
        assert server.frames_sent == len(times)
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_a_client_started_before_its_server_connects_once_the_server_is_up():
    threads = set(threading.enumerate())
    port = _free_port()
    async with open_camera(_client_config(port)) as cam:
        assert await cam.read(0.2) is None
        assert cam.state is CameraState.NO_FRAMES and "cannot connect" in cam.state_reason
        async with CameraStreamServer(LOOPBACK, port) as server:
            await _until(lambda: server.client_count == 1)
            server.publish(CameraFrame(5.0, _scene(64, 48), 1))
            frame = await cam.read(2.0)
            assert frame is not None and frame.t_s == 5.0
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_server_stop_shows_as_no_frames_and_the_client_reconnects_to_a_new_server():
    threads = set(threading.enumerate())
    server = CameraStreamServer(LOOPBACK, 0)
    await server.start()
    port = server.port
    async with open_camera(_client_config(port)) as cam:
        await _until(lambda: server.client_count == 1)
        server.publish(CameraFrame(1.0, _scene(64, 48), 1))
        assert (await cam.read(2.0)).seq == 1
        await server.stop()

        start = time.monotonic()
        assert await cam.read(0.3) is None
        assert time.monotonic() - start < 0.3 + 0.2
        assert cam.state is CameraState.NO_FRAMES
        assert "reconnecting" in cam.state_reason

        async with CameraStreamServer(LOOPBACK, port) as restarted:
            await _until(lambda: restarted.client_count == 1)
            restarted.publish(CameraFrame(2.0, _scene(64, 48), 1))
            frame = await cam.read(2.0)
            assert frame is not None and (frame.t_s, frame.seq) == (2.0, 1)
            assert cam.state is CameraState.STREAMING
            assert cam.connections == 2
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_a_slow_reader_gets_the_newest_frame_not_a_backlog():
    threads = set(threading.enumerate())
    async with (
        CameraStreamServer(LOOPBACK, 0) as server,
        open_camera(_client_config(server.port)) as cam,
    ):
        await _until(lambda: server.client_count == 1)
        for seq in range(20):
            server.publish(CameraFrame(seq / 30, _scene(64, 48), seq))
            await asyncio.sleep(0.01)
        # every frame reached the client, which kept only the newest decoded one
        await _until(lambda: server.frames_sent == 20 and cam.frames_dropped == 19)
        frame = await cam.read(1.0)
        assert frame is not None and frame.seq == 19
        assert await cam.read(0.05) is None  # nothing older left queued behind it
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_a_client_that_reads_nothing_does_not_grow_the_servers_memory():
    threads = set(threading.enumerate())
    noise = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    message_bytes = len(encode_frame_message(CameraFrame(0.0, noise, 0), 90))
    async with CameraStreamServer(LOOPBACK, 0, stall_timeout_s=30.0) as server:
        loop = asyncio.get_running_loop()
        stalled = await _stalled_client(server.port)  # connected, never reads
        await _until(lambda: server.client_count == 1)

        async def publish(n, start):
            peak = 0
            for seq in range(start, start + n):
                server.publish(CameraFrame(seq / 30, noise, seq))
                await asyncio.sleep(0.005)
                peak = max(peak, server.buffered_bytes)
            return peak

        tracemalloc.start()
        try:
            peak_first = await publish(40, 0)
            after_first, _ = tracemalloc.get_traced_memory()
            peak_second = await publish(160, 40)
            after_second, _ = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()

        bound = 2 * message_bytes + 256 * 1024  # one unsent + one in the socket buffer
        assert peak_first <= bound and peak_second <= bound
        # 4x the frames, no more memory: kept frames would add 160 x 0.9 MB; the margin is
        # for what the loop and the encoder thread allocate meanwhile on a loaded machine.
        assert after_second - after_first < 8 * message_bytes
        assert server.frames_encoded >= 50  # the encoder kept going; the client did not read
        assert server.frames_dropped >= 100

        prefix = await asyncio.wait_for(loop.sock_recv(stalled, 4), 2.0)
        assert struct.unpack(">I", prefix)[0] > HEADER.size  # what it holds is still a frame
        stalled.close()
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_a_client_that_accepts_nothing_is_disconnected_after_the_stall_timeout():
    threads = set(threading.enumerate())
    noise = np.random.default_rng(1).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    async with CameraStreamServer(LOOPBACK, 0, stall_timeout_s=0.3) as server:
        stalled = await _stalled_client(server.port)
        await _until(lambda: server.client_count == 1)
        deadline = time.monotonic() + 5.0
        seq = 0
        while server.client_count and time.monotonic() < deadline:
            server.publish(CameraFrame(seq / 30, noise, seq))
            seq += 1
            await asyncio.sleep(0.01)
        assert server.client_count == 0
        stalled.close()
    _assert_nothing_left(threads)


@pytest.mark.asyncio
async def test_a_stream_of_another_version_is_refused_as_failed():
    threads = set(threading.enumerate())
    message = bytearray(encode_frame_message(CameraFrame(1.0, _scene(64, 48), 1), 90))
    message[8] = VERSION + 1

    async def future_emulator(reader, writer):
        writer.write(bytes(message))
        await writer.drain()
        writer.close()

    server = await asyncio.start_server(future_emulator, LOOPBACK, 0)
    port = server.sockets[0].getsockname()[1]
    async with open_camera(_client_config(port)) as cam:
        await _until(lambda: cam.connections >= 1)
        assert await cam.read(0.3) is None
        assert cam.state is CameraState.FAILED
        assert f"version {VERSION + 1}" in cam.state_reason
    server.close()
    await server.wait_closed()
    _assert_nothing_left(threads)


def test_the_server_refuses_to_listen_beyond_loopback():
    with pytest.raises(ValueError, match="loopback"):
        CameraStreamServer("0.0.0.0", 0)


@pytest.mark.asyncio
async def test_a_renderer_may_reuse_its_buffer_right_after_publishing():
    threads = set(threading.enumerate())
    server = CameraStreamServer(LOOPBACK, 0)
    await server.start()
    async with open_camera(_client_config(server.port)) as cam:
        await _until(lambda: server.client_count == 1)
        buffer = _scene()
        original = buffer.copy()
        server.publish(CameraFrame(3.0, buffer, 9))
        buffer[:] = 0  # the next render starts in the same array before the encoder ran
        frame = await cam.read(2.0)
        assert frame is not None and cv2.PSNR(frame.image_bgr, original) > 35.0
        await server.stop()
        await server.stop()
        with pytest.raises(RuntimeError, match="not running"):
            server.publish(CameraFrame(4.0, buffer, 10))
    _assert_nothing_left(threads)
