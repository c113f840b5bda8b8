"""The DBC describes every frame the project puts on a bus, with its cycle time (issue 16.6).

A CAN tool reading our bus with coopland.dbc (``cantools decode``, SavvyCAN, a
logger) must know every identifier: each UAV's status at 0x200 + id, its
authenticator at 0x400 + id and the rover's authenticator at 0x180 included.
The frames decoded here are the ones fast mode sends, authenticators and all.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import cantools

from emulator.fast_link import FastRoverLink, _drain
from rover_link.codec import DBC_PATH, RoverLinkCodec, load_dbc
from rover_link.landing_policy import SafetyThresholds
from rover_link.messages import LandingWindow, RoverState, UavPhase, UavStatus

REPO = Path(__file__).resolve().parents[1]


def _generator():
    spec = importlib.util.spec_from_file_location("dbc_per_uav", REPO / "scripts/dbc_per_uav.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_per_uav_messages_are_exactly_what_the_generator_writes():
    text = DBC_PATH.read_text()
    assert _generator().expanded(text) == text, "run: python scripts/dbc_per_uav.py"


def test_every_message_has_a_cycle_time_and_every_uav_its_own_ids():
    db = load_dbc(whole=True)
    assert all(m.cycle_time and m.cycle_time > 0 for m in db.messages)
    ids = {m.frame_id for m in db.messages}
    assert {0x200 + u for u in range(1, 256)} <= ids
    assert {0x400 + u for u in range(1, 256)} <= ids
    assert 0x180 in ids


def _frames_of_a_fast_run():
    """Everything the rover and UAVs 1, 2 and 255 send in two seconds of fast mode."""
    link = FastRoverLink(
        SafetyThresholds(policy="route"),
        [1, 2, 255],
        route_window=lambda t: LandingWindow(max(0.0, 4.0 - t), 7.0 - t, 4.0),
    )
    listener = link._bus()  # a tool on the bus: hears every frame
    codec = RoverLinkCodec()
    try:
        for k in range(20):
            t = k * 0.1
            rover = RoverState(t, (t, 0.0, 0.4), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
            link.broadcast(rover)
            for uav in (1, 2, 255):
                link.hear(uav, t)
                link.report(uav, UavPhase.WAITING, t)
        frames = _drain(listener)
    finally:
        listener.shutdown()
        link.close()
    assert codec.decode(frames[0]) is not None
    return frames


def test_cantools_decodes_every_frame_the_project_sends():
    frames = _frames_of_a_fast_run()
    db = cantools.database.load_file(str(DBC_PATH))
    seen = set()
    for frame in frames:
        db.decode_message(frame.arbitration_id, frame.data)  # raises on an unknown id
        seen.add(frame.arbitration_id)
    assert {0x100, 0x101, 0x102, 0x103, 0x110, 0x114, 0x180, 0x201, 0x2FF, 0x401, 0x4FF} <= seen
    status = db.decode_message(0x202, frames[[f.arbitration_id for f in frames].index(0x202)].data)
    assert status["UavId"] == 2


def test_the_cantools_command_line_knows_a_uav_status(tmp_path):
    log = tmp_path / "candump.log"
    frame = RoverLinkCodec().encode_status(UavStatus(1.0, 2, UavPhase.LANDED, seq=1))
    log.write_text(f"(0.0) vcan0 {frame.arbitration_id:03X}#{frame.data.hex().upper()}\n")
    result = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", str(DBC_PATH)],
        input=log.read_text(),
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert "UavStatus2" in result.stdout and "Unknown frame id" not in result.stdout
    assert "LANDED" in result.stdout
