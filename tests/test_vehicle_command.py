"""``python -m emulator vehicle``: PX4-SITL-like vehicles alone, as a separate process.

The command runs as a user would start it (a subprocess, its ``ready``
lines on stdout), with its base ports moved to free loopback ports; plain
pymavlink sockets stand where MAVSDK (API ports) and a ground station (GCS
port) would listen, and a TCP client reads the camera stream.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from companion.sensing.camera_wire import LENGTH, decode_frame, message_length, parse_message
from emulator.loopback_ports import free_udp_port, free_udp_port_range

pytestmark = pytest.mark.timeout(60)
REPO = Path(__file__).resolve().parent.parent
TWO_UAVS = REPO / "scenarios" / "paper-9a-two-uav-straight.toml"


def start_vehicles(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "emulator", "vehicle", *args],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def ready_lines(process: subprocess.Popen[str], count: int) -> list[dict[str, str]]:
    lines = []
    assert process.stdout is not None
    for _ in range(count):
        line = process.stdout.readline()
        assert line.startswith("ready "), (line, process.stderr.read() if process.stderr else "")
        lines.append(dict(field.split("=", 1) for field in line.split()[1:]))
    return lines


def listen(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(0.2)
    return s


def heard(sock: socket.socket, seconds: float) -> list[mavlink.MAVLink_message]:
    parser = mavlink.MAVLink(None, 245, 190)
    messages = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        with contextlib.suppress(TimeoutError):
            data = sock.recv(65536)
            messages.extend(parser.parse_buffer(data) or [])
    return messages


def drain(sock: socket.socket) -> None:
    """Drop what queued up while the test looked elsewhere."""
    sock.setblocking(False)
    with contextlib.suppress(BlockingIOError):
        while True:
            sock.recv(65536)
    sock.settimeout(0.2)


def stop(process: subprocess.Popen[str]) -> int:
    process.send_signal(signal.SIGTERM)
    return process.wait(timeout=10)


def test_scenario_vehicles_stream_on_api_and_gcs_ports_and_serve_the_camera():
    api, gcs = free_udp_port_range(2), free_udp_port()
    sockets = [listen(api), listen(api + 1), listen(gcs)]
    process = start_vehicles(str(TWO_UAVS), "--api-port", str(api), "--gcs-port", str(gcs))
    try:
        ready = ready_lines(process, 2)
        assert [r["uav"] for r in ready] == ["1", "2"]
        assert [r["api"] for r in ready] == [f"127.0.0.1:{api}", f"127.0.0.1:{api + 1}"]
        assert {r["gcs"] for r in ready} == {f"127.0.0.1:{gcs}"}
        for index, sock in enumerate(sockets[:2]):
            drain(sock)
            messages = heard(sock, 1.2)
            assert {m.get_srcSystem() for m in messages} == {index + 1}
            beats = [m for m in messages if m.get_type() == "HEARTBEAT"]
            assert beats and mavutil.mode_string_v10(beats[-1]) == "POSCTL"
            assert beats[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # flying
            local = [m for m in messages if m.get_type() == "LOCAL_POSITION_NED"]
            assert len(local) > 30  # the onboard profile: 50 Hz
            assert local[-1].z == pytest.approx(-10.0, abs=0.3)  # 10 m up, as the file says
        drain(sockets[2])
        gcs_messages = heard(sockets[2], 1.2)
        assert {m.get_srcSystem() for m in gcs_messages} == {1, 2}
        gcs_local = [m for m in gcs_messages if m.get_type() == "LOCAL_POSITION_NED"]
        assert len(gcs_local) <= 2 * 2  # the normal profile: 1 Hz per vehicle

        host, port = ready[0]["camera"].split(":")
        with socket.create_connection((host, int(port)), timeout=5.0) as camera:
            camera.settimeout(5.0)
            prefix = camera.recv(LENGTH.size, socket.MSG_WAITALL)
            body = camera.recv(message_length(prefix), socket.MSG_WAITALL)
            header, payload = parse_message(body)
            frame = decode_frame(header, payload)
        assert frame.image_bgr.shape == (480, 640, 3)
        assert stop(process) == 0
    finally:
        if process.poll() is None:
            process.kill()
        for sock in sockets:
            sock.close()


async def _arm_over_the_gcs_link(gcs_port: int) -> tuple[int, int]:
    loop = asyncio.get_running_loop()
    sock = listen(gcs_port)
    sock.setblocking(False)
    parser = mavlink.MAVLink(None, 255, 190)
    try:
        data, vehicle_addr = await asyncio.wait_for(loop.sock_recvfrom(sock, 65536), 5.0)
        encoder = mavlink.MAVLink(None, 255, 190)
        packet = encoder.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(encoder)
        await loop.sock_sendto(sock, packet, vehicle_addr)
        async with asyncio.timeout(5.0):
            while True:
                data, _ = await loop.sock_recvfrom(sock, 65536)
                for m in parser.parse_buffer(data) or []:
                    if m.get_type() == "COMMAND_ACK" and m.command == 400:
                        ack = m.result
                    if m.get_type() == "HEARTBEAT" and m.base_mode & 128:
                        return ack, m.get_srcSystem()
    finally:
        sock.close()


def test_without_a_scenario_one_vehicle_waits_on_the_ground_and_a_gcs_can_arm_it():
    api, gcs = free_udp_port(), free_udp_port()
    process = start_vehicles("--api-port", str(api), "--gcs-port", str(gcs))
    try:
        (ready,) = ready_lines(process, 1)
        assert "camera" not in ready
        with listen(api) as sock:
            messages = heard(sock, 1.2)
        extended = [m for m in messages if m.get_type() == "EXTENDED_SYS_STATE"]
        assert extended[-1].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        beat = next(m for m in messages if m.get_type() == "HEARTBEAT")
        assert not beat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        ack, system = asyncio.run(_arm_over_the_gcs_link(gcs))
        assert (ack, system) == (mavlink.MAV_RESULT_ACCEPTED, 1)
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=10) == 0
    finally:
        if process.poll() is None:
            process.kill()


def test_bad_ports_are_refused_with_status_2():
    result = subprocess.run(
        [sys.executable, "-m", "emulator", "vehicle", "--api-port", "70000"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert result.returncode == 2
    assert "--api-port" in result.stderr
