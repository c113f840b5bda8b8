"""The companion service against the emulated PX4 over loopback, with the real MAVSDK 4.

Each test flies one failure path of the service end to end and checks the
safe action on the vehicle itself (its PX4 mode, the setpoints it received),
the one log line, the exit status and what systemd was told through a fake
NOTIFY_SOCKET (a unix datagram socket in tmp_path, as systemd provides).
"""

from __future__ import annotations

import asyncio
import logging
import socket
import subprocess
import sys
import threading
import tomllib
from pathlib import Path

import mavsdk
import numpy as np
import pytest

from companion.offboard.mavsdk_link import MavsdkVehicleLink
from companion.service.config import ConfigError, load_service_config, parse_service_config
from companion.service.flight_service import EXIT_OK, FlightService, service_clock
from emulator.fast_runner import pipeline_config
from emulator.hil_runner import HilKeys, companion_tables, toml_text
from emulator.loopback_ports import free_udp_port
from emulator.mavlink_vehicle import EmulatedPx4
from emulator.px4.modes import HOLD, OFFBOARD, POSCTL
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.scenario import VehicleSpec
from emulator.scenario_loader import load_scenario
from rover_link.key_files import generate
from rover_link.systemd_health import ServiceHealth

ROOT = Path(__file__).resolve().parents[1]
KEY = "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff"
ROVER_PUB = "3ccd241cffc9b3618044b97d036d8614593d8b017c340f1dee8773385517654b"  # of KEY as a seed
HOVER = VehicleSpec().hover_thrust


@pytest.fixture(scope="module", autouse=True)
def quiet_mavsdk_logs():
    mavsdk.log_subscribe(lambda level, message, file, line: True)


def free_port() -> int:
    return free_udp_port()


def config_data(port: int, **watchdog) -> dict:
    return {
        "vehicle": {
            "connection_url": f"udpin://127.0.0.1:{port}",
            "system_id": 1,
            "ready_timeout_s": 10.0,
        },
        "mission": {
            "uav_id": 1,
            "estimator": "truth",
            "station_behind_m": 8.0,
            "station_left_m": 0.0,
            "station_height_m": 9.6,
        },
        "rover_link": {
            "transport": "udp",
            "bind": "127.0.0.1:0",
            "peers": ["127.0.0.1:9"],
            "key_hex": KEY,
            "rover_public_key_hex": ROVER_PUB,
        },
        "watchdog": watchdog,
    }


def vehicle_at(port: int, z: float, **kwargs) -> EmulatedPx4:
    airframe = PointMassQuadrotor(
        VehicleSpec(), QuadrotorState(np.array([0.0, 0.0, z]), np.zeros(3), yaw_rad=0.0)
    )
    return EmulatedPx4(1, port, airframe, **kwargs)


def field_config_data(port: int, tmp_path: Path) -> dict:
    """The shipped field config, with only its links moved to loopback (and keys of its own)."""
    data = tomllib.loads((ROOT / "companion/examples/companion-px4-serial.toml").read_text())
    keys = tmp_path / "keys"
    if not keys.exists():
        generate(keys, rover=True, uav_ids=[1])  # what rover-link keygen makes
    data["vehicle"]["connection_url"] = f"udpin://127.0.0.1:{port}"
    data["rover_link"].update(
        bind="127.0.0.1:0",
        peers=["127.0.0.1:9"],
        key_file=str(keys / "uav-1.key"),
        rover_public_key_files=[str(keys / "rover.pub")],
    )
    data["rover_link"].pop("counter_file", None)
    data.pop("log", None)  # the field log goes to /var/lib: not in a test
    return data


async def fly(
    port: int, stop: asyncio.Event, data: dict | None = None, **watchdog
) -> tuple[FlightService, int]:
    data = data if data is not None else config_data(port, **watchdog)
    config = parse_service_config(data, "test.toml", Path("."))
    clock = service_clock()
    link = MavsdkVehicleLink(config.vehicle.connection_url, expected_system_id=1, clock=clock)
    service = FlightService(config, link, rover=None, clock=clock)
    try:
        status = await asyncio.wait_for(service.run(stop), 40.0)
    finally:
        await link.close()
    return service, status


# ------------------------------------------------------------------ config


def test_example_configs_validate_and_errors_name_every_bad_key(tmp_path):
    config = load_service_config(ROOT / "companion/examples/companion-emulator.toml")
    assert config.camera is not None and config.camera.kind == "emulator-stream"
    serial = (ROOT / "companion/examples/companion-px4-serial.toml").read_text()
    generate(tmp_path / "keys", rover=True, uav_ids=[1])  # what rover-link keygen makes
    path = tmp_path / "c.toml"
    path.write_text(serial)
    serial_config = load_service_config(path)
    assert serial_config.vehicle.connection_url == "serial:///dev/ttyAMA0:921600"
    assert serial_config.rover_link.settings.keys.own_id == 1  # MACs as itself, not the rover
    assert serial_config.rover_link.settings.keys.signing_key is None

    data = config_data(14540)
    data["vehicle"]["connection_url"] = "http://nope"
    data["mission"]["estimator"] = "vision"  # needs a [camera]
    data["watchdog"] = {"max_setpoint_age_s": -1.0, "typo_s": 1}
    with pytest.raises(ConfigError) as err:
        parse_service_config(data, "bad.toml", tmp_path)
    text = "\n".join(err.value.errors)
    for key_name in ("vehicle.connection_url", "watchdog.max_setpoint_age_s", "watchdog.typo_s"):
        assert f"bad.toml: key '{key_name}'" in text
    assert "key 'camera'" in text


def test_check_config_exits_2_naming_the_key_and_0_when_good(tmp_path):
    bad = tmp_path / "bad.toml"
    data = config_data(14540)
    data["mission"]["uav_id"] = 0
    bad.write_text(toml_text(data))
    run = [sys.executable, "-m", "companion", "check-config", "--config"]
    result = subprocess.run([*run, str(bad)], capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert "key 'mission.uav_id'" in result.stderr
    good = subprocess.run(
        [*run, str(ROOT / "companion/examples/companion-emulator.toml")],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert good.returncode == 0, good.stderr


def test_hil_companion_config_builds_the_pipeline_fast_mode_builds():
    scenario = load_scenario(ROOT / "scenarios/paper-9a-two-uav-straight.toml")
    for spec in scenario.uavs:
        keys = HilKeys.generate([spec.id])
        tables = companion_tables(spec, scenario, "truth", 14540, 47801, 47800, keys, None)
        data = tomllib.loads(toml_text(tables))
        built = parse_service_config(data, "hil.toml", Path(".")).pipeline_config()
        fast = pipeline_config(spec, scenario)
        assert built.station == fast.station
        assert built.controller == fast.controller
        assert built.goal_m == fast.goal_m and built.automaton == fast.automaton


# ------------------------------------------------------------------ flights


async def pilot_engages(vehicle: EmulatedPx4, timeout_s: float = 20.0) -> None:
    """The pilot flips the RC mode switch to Offboard once PX4 would accept it."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not vehicle.rc_mode_switch(OFFBOARD):
        assert loop.time() < deadline, "the companion never streamed a setpoint to engage on"
        await asyncio.sleep(0.05)


async def serve_for(port: int, seconds: float, **kwargs) -> tuple[FlightService, int]:
    """Run the service for ``seconds`` after it is up, then SIGTERM-equivalent stop."""
    stop = asyncio.Event()
    asyncio.get_running_loop().call_later(seconds, stop.set)
    return await fly(port, stop, **kwargs)


@pytest.mark.asyncio
@pytest.mark.timeout(60)
async def test_on_the_field_config_next_to_a_landed_armable_vehicle_it_never_arms(tmp_path):
    port = free_port()
    async with vehicle_at(port, 0.0) as vehicle:
        service, status = await serve_for(port, 5.0, data=field_config_data(port, tmp_path))
        assert not vehicle.armed and vehicle.stats.setpoints == 0
    assert status == EXIT_OK
    assert service.supervisor.engagement.value == "idle"


@pytest.mark.asyncio
@pytest.mark.timeout(60)
async def test_on_the_field_config_next_to_a_vehicle_in_position_mode_it_does_not_engage(
    tmp_path,
):
    port = free_port()
    async with vehicle_at(port, 10.0, start_mode=POSCTL) as vehicle:
        service, status = await serve_for(port, 5.0, data=field_config_data(port, tmp_path))
        # It streams only the priming setpoint PX4 needs for the pilot's switch; PX4 ignores
        # it outside Offboard, and nothing changes the pilot's mode, not even the shutdown.
        assert vehicle.mode == POSCTL and vehicle.armed
        assert vehicle.stats.setpoints > 0
    assert status == EXIT_OK and service.supervisor.engagements == 0


@pytest.mark.asyncio
@pytest.mark.timeout(90)
async def test_after_a_pilot_takeover_it_sends_nothing_more_and_no_mode_on_shutdown(
    caplog, tmp_path
):
    port = free_port()
    caplog.set_level(logging.INFO, logger="companion.service")
    stop = asyncio.Event()
    async with vehicle_at(port, 10.0, start_mode=POSCTL) as vehicle:
        counts: dict[str, int] = {}

        async def pilot() -> None:
            await pilot_engages(vehicle)
            while vehicle.stats.setpoints < 150:  # the companion flies for a while
                await asyncio.sleep(0.05)
            assert vehicle.mode == OFFBOARD
            vehicle.rc_mode_switch(POSCTL)  # the pilot takes over
            await asyncio.sleep(2.0)  # PX4's heartbeat (1 Hz) tells the companion
            counts["after"] = vehicle.stats.setpoints
            await asyncio.sleep(3.0)
            counts["later"] = vehicle.stats.setpoints
            stop.set()

        piloting = asyncio.create_task(pilot())
        service, status = await fly(port, stop, field_config_data(port, tmp_path))
        await piloting
        assert vehicle.mode == POSCTL  # the shutdown did not take it from the pilot
    assert status == EXIT_OK
    assert counts["later"] == counts["after"], "setpoints kept coming after the takeover"
    assert service.supervisor.engagement.value == "handed_over"
    assert "let go for good" in caplog.text


@pytest.mark.asyncio
@pytest.mark.timeout(60)
async def test_a_restart_next_to_a_vehicle_still_in_offboard_does_not_fly_it():
    port = free_port()
    async with vehicle_at(port, 10.0, start_mode=OFFBOARD) as vehicle:
        # PX4 in Offboard with no stream: its offboard-loss failsafe acts (COM_OF_LOSS_T);
        # the restarted companion must not feed it a fresh stream first.
        service, status = await serve_for(port, 4.0)
        assert vehicle.mode != OFFBOARD
    assert status == EXIT_OK and service.supervisor.engagements == 0


@pytest.mark.asyncio
@pytest.mark.timeout(60)
async def test_offboard_refused_leaves_the_pilot_in_charge(caplog):
    port = free_port()
    async with vehicle_at(port, 10.0, start_mode=POSCTL, refuse_offboard=True) as vehicle:

        async def pilot_tries() -> None:
            for _ in range(40):
                assert not vehicle.rc_mode_switch(OFFBOARD)
                await asyncio.sleep(0.1)

        trying = asyncio.create_task(pilot_tries())
        service, status = await serve_for(port, 5.0)
        await trying
        assert vehicle.mode == POSCTL
    assert status == EXIT_OK and service.supervisor.engagements == 0


class StallingEstimator:
    """The real truth estimator whose thread hangs after a few cycles (a stuck pipeline)."""

    source = "truth"

    def __init__(self, inner, healthy_cycles: int) -> None:
        self.inner = inner
        self.calls = 0
        self.healthy_cycles = healthy_cycles
        self.release = threading.Event()

    def update(self, telemetry, frame, rover):
        self.calls += 1
        if self.calls > self.healthy_cycles:
            self.release.wait(40.0)  # released by the test; long enough for a loaded machine
        return self.inner.update(telemetry, frame, rover)


@pytest.mark.asyncio
@pytest.mark.timeout(60)
async def test_stalled_pipeline_flies_hold_climb_starves_systemd_then_px4_hold(
    tmp_path, monkeypatch, caplog
):
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(tmp_path / "notify"))
    notify.setblocking(False)
    monkeypatch.setenv("NOTIFY_SOCKET", str(tmp_path / "notify"))
    monkeypatch.setenv("WATCHDOG_USEC", "200000")
    caplog.set_level(logging.INFO, logger="companion.service")
    port = free_port()
    stalled_thrusts: list[float] = []
    messages: list[str] = []
    stallers: list[StallingEstimator] = []
    try:
        async with vehicle_at(port, 10.0, start_mode=POSCTL) as vehicle:
            config = parse_service_config(
                config_data(port, hold_timeout_s=1.5), "test.toml", Path(".")
            )
            clock = service_clock()
            link = MavsdkVehicleLink(
                config.vehicle.connection_url, expected_system_id=1, clock=clock
            )
            service = FlightService(config, link, rover=None, health=ServiceHealth(), clock=clock)
            new_pipeline = service.cycle.new_pipeline

            def stalling_pipeline():
                pipeline = new_pipeline()
                stallers.append(StallingEstimator(pipeline.estimator, healthy_cycles=50))
                pipeline.estimator = stallers[-1]
                return pipeline

            service.cycle.new_pipeline = stalling_pipeline
            stop = asyncio.Event()
            task = asyncio.create_task(service.run(stop))
            await pilot_engages(vehicle)
            try:
                while vehicle.mode != HOLD:
                    assert not task.done()
                    await asyncio.sleep(0.05)
                    sp = vehicle.offboard_setpoint
                    if stallers and stallers[0].calls > 50 and sp is not None:
                        stalled_thrusts.append(sp.thrust)
                    while True:
                        try:
                            messages.append(notify.recv(4096).decode())
                        except BlockingIOError:
                            break
                stop.set()
                status = await asyncio.wait_for(task, 30.0)
            finally:
                for staller in stallers:
                    staller.release.set()
                await link.close()
            assert vehicle.mode == HOLD
    finally:
        notify.close()
    assert status == EXIT_OK
    assert messages[0].startswith("READY=1")
    stall = next(i for i, m in enumerate(messages) if "pipeline stalled" in m)
    assert any(m.startswith("WATCHDOG=1") for m in messages[:stall])
    assert not any(m.startswith("WATCHDOG=1") for m in messages[stall:])
    # Not the stale pipeline command: level at more than hover thrust, then PX4 Hold.
    assert stalled_thrusts and stalled_thrusts[-1] == pytest.approx(HOVER + 0.04, abs=1e-4)
    assert "pipeline stalled" in caplog.text and "PX4 Hold" in caplog.text
    assert service.supervisor.engagement.value == "released"


@pytest.mark.asyncio
@pytest.mark.timeout(60)
async def test_stale_telemetry_hands_the_vehicle_to_px4_hold(caplog):
    port = free_port()
    caplog.set_level(logging.INFO, logger="companion.service")
    stop = asyncio.Event()
    async with vehicle_at(port, 10.0, start_mode=POSCTL) as vehicle:

        async def blackout() -> None:
            await pilot_engages(vehicle)
            while vehicle.stats.setpoints < 100:
                await asyncio.sleep(0.05)
            vehicle.telemetry_blackout_until(vehicle.now() + 1.5)
            while vehicle.mode != HOLD:
                await asyncio.sleep(0.05)
            await asyncio.sleep(1.0)
            stop.set()

        task = asyncio.create_task(blackout())
        service, status = await fly(port, stop)
        await task
        assert vehicle.mode == HOLD
    assert status == EXIT_OK
    assert "telemetry" in service.supervisor.reason.text
    assert service.supervisor.engagement.value == "released"


@pytest.mark.asyncio
@pytest.mark.timeout(60)
async def test_stop_request_while_flying_leaves_offboard_into_px4_hold(caplog):
    port = free_port()
    caplog.set_level(logging.INFO, logger="companion.service")
    stop = asyncio.Event()
    async with vehicle_at(port, 10.0, start_mode=POSCTL) as vehicle:

        async def stop_once_flying() -> None:
            await pilot_engages(vehicle)
            while vehicle.stats.setpoints < 150:
                await asyncio.sleep(0.05)
            stop.set()

        stopper = asyncio.create_task(stop_once_flying())
        service, status = await fly(port, stop)
        await stopper
        assert vehicle.mode == HOLD
    assert status == EXIT_OK
    assert service.setpoints_sent > 50
    assert "leaving while flying: hold" in caplog.text
