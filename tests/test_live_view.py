"""The live view: a Foxglove WebSocket client (written here from the protocol, with the
`websockets` library) connects to a live run on 127.0.0.1, subscribes to the transforms and
the camera image, and receives them — decoded with Foxglove's own schema package."""

from __future__ import annotations

import asyncio
import json
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
import websockets
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform

from companion.flight_log import FlightRecorder
from companion.flight_log.live_view import LiveView, LiveViewError, parse_address
from emulator.loopback_ports import free_tcp_port

REPO = Path(__file__).resolve().parents[1]
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01  # server → client binary opcode: subscription id, log time, payload
WANTED = ("/tf/uav1", "/tf/uav1/camera", "/tf/rover", "/uav1/frame")


async def _receive(url: str, topics: tuple[str, ...], timeout_s: float) -> dict[str, list]:
    """Connect, subscribe to ``topics`` as they are advertised, collect (log time, payload)."""
    got: dict[str, list] = {t: [] for t in topics}
    subscribed: dict[int, str] = {}
    deadline = time.monotonic() + timeout_s
    while True:  # the server may still be starting
        try:
            ws = await websockets.connect(url, subprotocols=SUBPROTOCOLS, max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.1)
    async with ws:
        assert ws.subprotocol in SUBPROTOCOLS
        while time.monotonic() < deadline and not all(len(got[t]) >= 3 for t in topics):
            try:
                raw = await asyncio.wait_for(ws.recv(), max(0.01, deadline - time.monotonic()))
            except (TimeoutError, websockets.ConnectionClosed):
                break
            if isinstance(raw, str):
                message = json.loads(raw)
                if message.get("op") == "advertise":
                    wanted = [c for c in message["channels"] if c["topic"] in topics]
                    subs = [{"id": 100 + c["id"], "channelId": c["id"]} for c in wanted]
                    for c in wanted:
                        subscribed[100 + c["id"]] = c["topic"]
                        got.setdefault(c["topic"] + "#schema", []).append(c["schemaName"])
                    if subs:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                elif message.get("op") == "status" and "Unknown channel ID" in message["message"]:
                    # The SDK can see a subscription before it has filed the channel it just
                    # advertised: ask again, as a client whose panel opens a moment later would.
                    channel_id = int(message["message"].rsplit(":", 1)[1])
                    await asyncio.sleep(0.05)
                    retry = [{"id": 100 + channel_id, "channelId": channel_id}]
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": retry}))
            elif raw[0] == MESSAGE_DATA:
                sub_id, log_time = struct.unpack_from("<IQ", raw, 1)
                got[subscribed[sub_id]].append((log_time, raw[13:]))
    return got


def test_a_live_fast_run_serves_transforms_and_the_image_to_a_foxglove_client():
    port = free_tcp_port()
    scenario = str(REPO / "scenarios/paper-6b-straight-2mps.toml")
    run = subprocess.Popen(
        [sys.executable, "-m", "emulator", "run", scenario,
         "--estimator", "vision", "--live", f"127.0.0.1:{port}", "--live-pace", "1", "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        got = asyncio.run(_receive(f"ws://127.0.0.1:{port}", WANTED, timeout_s=20.0))
    finally:
        run.terminate()
        out, _ = run.communicate(timeout=30)
    assert all(len(got[t]) >= 3 for t in WANTED), {t: len(got[t]) for t in WANTED}
    assert got["/tf/uav1#schema"] == ["foxglove.FrameTransform"]
    assert got["/uav1/frame#schema"] == ["foxglove.CompressedImage"]
    edges = set()
    for topic in ("/tf/uav1", "/tf/uav1/camera", "/tf/rover"):
        for _, payload in got[topic]:
            tf = FrameTransform.FromString(payload)
            edges.add((tf.parent_frame_id, tf.child_frame_id))
    assert edges == {("world", "uav1"), ("uav1", "uav1/camera"), ("world", "rover")}
    frame = json.loads(got["/uav1/frame"][0][1])
    assert frame["frame_id"] == "uav1/camera" and frame["format"] == "jpeg" and frame["data"]
    times = [t for t, _ in got["/tf/uav1"]]
    assert times == sorted(times)  # the client saw the run in the order it flew
    assert f"live view: ws://127.0.0.1:{port}" in out


def test_the_live_view_binds_to_loopback_by_default_and_says_what_it_needs():
    view = LiveView(port=0)
    try:
        assert view.host == "127.0.0.1" and view.port > 0
        assert view.url == f"ws://127.0.0.1:{view.port}"
        with pytest.raises(LiveViewError, match="cannot serve"):
            LiveView(port=view.port)  # taken
    finally:
        view.close()
    assert parse_address("8765") == ("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    with pytest.raises(ValueError):
        parse_address("localhost:http")


def test_a_recorder_can_serve_live_without_writing_a_file(tmp_path):
    view = LiveView(port=0)
    recorder = FlightRecorder(None, clock_description="test", live=view)
    assert recorder.recording and recorder.paths == []
    recorder.close()
    assert not recorder.recording and not view.recording


def test_emulator_vehicle_serves_the_rover_and_each_vehicle_live():
    from emulator.loopback_ports import free_udp_port_range

    port = free_tcp_port()
    api = free_udp_port_range(2)
    scenario = str(REPO / "scenarios/paper-9a-two-uav-straight.toml")
    vehicles = subprocess.Popen(
        [sys.executable, "-m", "emulator", "vehicle", scenario,
         "--api-port", str(api), "--gcs-port", "0", "--live", f"127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        topics = ("/tf/rover", "/tf/uav1", "/tf/uav2", "/tf/uav2/camera", "/rover/scene")
        got = asyncio.run(_receive(f"ws://127.0.0.1:{port}", topics, timeout_s=15.0))
    finally:
        vehicles.terminate()
        out, err = vehicles.communicate(timeout=30)
    assert all(len(got[t]) >= 3 for t in topics), ({t: len(got[t]) for t in topics}, err)
    start = FrameTransform.FromString(got["/tf/uav2"][0][1]).translation
    rover = FrameTransform.FromString(got["/tf/rover"][0][1]).translation
    assert start.z == pytest.approx(10.0, abs=0.5)  # Fig. 9a: 10 m up, 4 m to the side
    assert abs(start.y - rover.y) == pytest.approx(4.0, abs=0.5)
    assert f"live view: ws://127.0.0.1:{port}" in out
