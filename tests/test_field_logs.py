"""Field logs (issue 16.5): on in the field config, kept within total size and age, and each
holding PX4's clock (SYSTEM_TIME through MAVSDK's MavlinkDirect) so it lines up with the .ulg."""

from __future__ import annotations

import asyncio
import os
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from companion.flight_log import FlightLog
from companion.flight_log.retention import Retention, flight_logs, prune
from companion.offboard.mavsdk_link import MavsdkVehicleLink
from companion.service.config import ConfigError, parse_service_config
from companion.service.flight_log_setup import flight_recorder
from emulator.loopback_ports import free_tcp_port, free_udp_port
from emulator.mavlink_vehicle import EmulatedPx4
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.scenario import VehicleSpec
from rover_link.key_files import generate

REPO = Path(__file__).resolve().parents[1]
FIELD_CONFIG = REPO / "companion/examples/companion-px4-serial.toml"
DAY_S = 86400.0


def _log_file(folder: Path, name: str, size: int, age_days: float, now: float) -> Path:
    path = folder / name
    path.write_bytes(b"\0" * size)
    os.utime(path, (now - age_days * DAY_S, now - age_days * DAY_S))
    return path


def test_retention_removes_old_logs_then_the_oldest_until_the_folder_fits(tmp_path):
    now = 1_800_000_000.0
    old = _log_file(tmp_path, "uav1_20260101T000000Z.mcap", 100, 40, now)
    a = _log_file(tmp_path, "uav1_20260201T000000Z_000.mcap", 400, 10, now)
    b = _log_file(tmp_path, "uav1_20260201T000000Z_001.mcap", 300, 9, now)
    c = _log_file(tmp_path, "uav2_20260210T000000Z.mcap", 300, 2, now)
    other = _log_file(tmp_path, "notes.mcap", 10_000, 400, now)  # not the recorder's: kept
    truth = _log_file(tmp_path, "truth_20260101T000000Z.mcap", 10_000, 400, now)
    removed = prune(tmp_path, Retention(max_total_bytes=1000, max_age_days=30), now_s=now)
    assert removed == [old]  # 400 + 300 + 300 = 1000 fits
    removed = prune(
        tmp_path, Retention(max_total_bytes=1000, max_age_days=30), reserve_bytes=250, now_s=now
    )
    assert removed == [a]  # room for the next flight: the oldest goes first
    assert flight_logs(tmp_path) == [b, c]
    assert other.exists() and truth.exists()
    assert prune(tmp_path, Retention(), now_s=now) == []  # no bounds: nothing goes


def test_the_field_config_records_every_flight_with_retention_and_no_live_view(tmp_path):
    data = tomllib.loads(FIELD_CONFIG.read_text())
    generate(tmp_path / "keys", rover=True, uav_ids=[1])  # what rover-link keygen makes
    data["rover_link"]["counter_file"] = str(tmp_path / "counter")
    config = parse_service_config(data, str(FIELD_CONFIG), tmp_path)
    assert config.log.folder == Path("/var/log/coopland")
    assert config.log.keep_total_mb == 4000 and config.log.keep_days == 30
    assert config.live.enabled is False and config.live.host == "127.0.0.1"
    unit = (REPO / "deploy/systemd/coopland-companion.service").read_text()
    assert "LogsDirectory=coopland" in unit  # /var/log/coopland is the unit's to write


def _config(tmp_path: Path, log: dict | None = None, live: dict | None = None):
    data = tomllib.loads(FIELD_CONFIG.read_text())
    if not (tmp_path / "keys").exists():
        generate(tmp_path / "keys", rover=True, uav_ids=[1])  # what rover-link keygen makes
    data["rover_link"]["counter_file"] = str(tmp_path / "counter")
    data.pop("log", None), data.pop("live", None)
    if log is not None:
        data["log"] = log
    if live is not None:
        data["live"] = live
    return parse_service_config(data, "test.toml", tmp_path)


def test_log_and_live_tables_are_checked_key_by_key(tmp_path):
    with pytest.raises(ConfigError) as bad:
        _config(tmp_path, log={"folder": "logs", "keep_total_mb": -1, "keep_day": 3})
    text = "\n".join(bad.value.errors)
    assert "log.keep_total_mb" in text and "log.keep_day" in text and "keep_days" in text
    with pytest.raises(ConfigError) as bad:
        _config(tmp_path, live={"enabled": "yes", "port": 70000})
    text = "\n".join(bad.value.errors)
    assert "live.enabled" in text and "live.port" in text
    assert _config(tmp_path).live.enabled is False  # no [live]: off


def test_the_service_prunes_then_records_and_serves_live_on_loopback(tmp_path):
    folder = tmp_path / "logs"
    folder.mkdir()
    now = time.time()
    old = _log_file(folder, "uav1_20250101T000000Z.mcap", 10, 400, now)
    port = free_tcp_port()
    config = _config(
        tmp_path,
        log={"folder": "logs", "keep_days": 30, "keep_total_mb": 1},
        live={"enabled": True, "port": port},
    )
    recorder = flight_recorder(config)
    assert recorder is not None
    try:
        assert not old.exists()
        assert recorder.paths and recorder.paths[0].parent == folder
        live = recorder._sinks[-1]
        assert live.url == f"ws://127.0.0.1:{port}"
    finally:
        recorder.close()
    assert FlightLog(recorder.paths[0]).complete


@pytest.mark.asyncio
async def test_mavsdk_reads_the_emulated_px4s_system_time_into_clock_readings_for_the_log():
    """The emulated PX4 streams SYSTEM_TIME as PX4 does (1 Hz); MAVSDK's MavlinkDirect hands
    each to the link as an AutopilotTime: PX4's boot time against the companion's clock."""
    port = free_udp_port()
    airframe = PointMassQuadrotor(VehicleSpec(), QuadrotorState(np.zeros(3), np.zeros(3)))
    readings, origins = [], []
    async with EmulatedPx4(1, port, airframe, stream_rates_hz={"SYSTEM_TIME": 10.0}):
        link = MavsdkVehicleLink(f"udpin://127.0.0.1:{port}", clock=time.monotonic)
        link.on_autopilot_time = readings.append
        link.on_geodetic_origin = lambda *lla: origins.append(lla)
        try:
            await link.connect(10.0)
            await asyncio.sleep(1.0)
        finally:
            await link.close()
    assert len(readings) >= 5
    offsets = [r.t_s - r.boot_time_us * 1e-6 for r in readings]
    assert max(offsets) - min(offsets) < 0.05  # one clock against the other, steady
    assert all(r.source == "SYSTEM_TIME" and abs(r.unix_time_us * 1e-6 - time.time()) < 60
               for r in readings)  # fmt: skip
    boots = [r.boot_time_us for r in readings]
    assert boots == sorted(boots) and boots[-1] - boots[0] >= 0.5e6
    # And where its local frame sits on the earth (GPS_GLOBAL_ORIGIN: PX4 SITL's home here),
    # which puts the companion's log on the Map panel.
    ((lat, lon, alt),) = origins
    assert (lat, lon) == pytest.approx((47.397742, 8.545594), abs=1e-7)
    assert alt == pytest.approx(488.0, abs=1e-3)  # MAVSDK hands it over as a float32
