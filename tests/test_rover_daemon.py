"""The rover daemon as systemd runs it: config check, exit codes, READY and a health-fed watchdog.

systemd is played by a unix datagram socket in tmp_path given as NOTIFY_SOCKET,
exactly what sd_notify writes to; every network socket is on 127.0.0.1.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import shutil
import signal
import socket
import stat
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from rover_link import daemon
from rover_link.codec import RoverLinkCodec
from rover_link.daemon_config import RoverSettings, load_config
from rover_link.messages import RoverState
from rover_link.rover_sources import RoverSource

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((REPO / "rover_link" / "examples").glob("rover-*.toml"))


def _run_cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rover_link", *args],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        check=False,
    )


@contextlib.contextmanager
def notify_socket(tmp_path: Path) -> Iterator[socket.socket]:
    """A fake systemd notify socket; a short path because AF_UNIX paths end at 108 bytes."""
    path = tmp_path / "notify"
    if len(str(path)) > 100:
        pytest.skip("tmp_path too long for an AF_UNIX socket path")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        sock.bind(str(path))
        sock.setblocking(False)
        yield sock
    finally:
        sock.close()


def _stop(process: subprocess.Popen[str]) -> str:
    """Kill the daemon if a test left it running; its stderr."""
    if process.poll() is None:
        process.kill()
        process.wait(timeout=10)
    stderr = process.stderr.read() if process.stderr else ""
    if process.stderr:
        process.stderr.close()
    return stderr


def _drain(sock: socket.socket) -> list[str]:
    messages = []
    while True:
        try:
            messages.append(sock.recv(4096).decode())
        except BlockingIOError:
            return messages


def _emulator_config(tmp_path: Path, peer_port: int) -> Path:
    """The shipped emulator example, moved onto ports the kernel picks (no clash with others)."""
    text = (REPO / "rover_link" / "examples" / "rover-emulator.toml").read_text()
    text = text.replace('"127.0.0.1:47900"', '"127.0.0.1:0"')
    text = text.replace('"127.0.0.1:47800"', '"127.0.0.1:0"')
    text = text.replace('["127.0.0.1:47801", "127.0.0.1:47802"]', f'["127.0.0.1:{peer_port}"]')
    path = tmp_path / "rover.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("example", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_shipped_rover_configs_pass_check_config(tmp_path: Path, example: Path) -> None:
    config = tmp_path / example.name
    config.write_text(example.read_text())
    made = _run_cli("keygen", "--dir", str(tmp_path / "keys"), "--rover", "--uav", "1", "2")
    assert made.returncode == 0, made.stderr  # what install.sh runs
    result = _run_cli("check-config", "--config", str(config))
    assert result.returncode == 0, result.stderr
    assert f"{config}: ok" in result.stderr


def test_shipped_examples_cover_field_can_and_emulator() -> None:
    assert {p.name for p in EXAMPLES} >= {
        "rover-field.toml",
        "rover-can.toml",
        "rover-emulator.toml",
    }


@pytest.mark.parametrize("command", ["daemon", "check-config"])
def test_bad_config_exits_2_naming_the_key(tmp_path: Path, command: str) -> None:
    config = _emulator_config(tmp_path, 9)
    config.write_text(config.read_text().replace("rate_hz = 10", 'rate_hz = "fast"'))
    with notify_socket(tmp_path) as sock:
        env = {**os.environ, "NOTIFY_SOCKET": str(tmp_path / "notify")}
        result = _run_cli(command, "--config", str(config), env=env)
        assert result.returncode == 2
        assert f"{config}: key 'broadcast.rate_hz': expected a finite number" in result.stderr
        assert not any("READY=1" in m for m in _drain(sock)), "a bad config must never be READY"


def test_missing_config_file_exits_2() -> None:
    result = _run_cli("daemon", "--config", "/nonexistent/rover.toml")
    assert result.returncode == 2
    assert "/nonexistent/rover.toml: no such file" in result.stderr


def test_log_lines_carry_journald_priorities_under_systemd(tmp_path: Path) -> None:
    config = _emulator_config(tmp_path, 9)
    config.write_text(config.read_text().replace("uav_ids = [1, 2]", "uav_ids = [1, 1]"))
    env = {**os.environ, "JOURNAL_STREAM": "8:1234"}
    result = _run_cli("check-config", "--config", str(config), env=env)
    assert result.returncode == 2
    lines = result.stderr.splitlines()
    assert lines and all(line.startswith("<3>rover_link.daemon: ") for line in lines)
    assert "key 'queue.uav_ids'" in lines[0]


def test_daemon_reports_ready_feeds_watchdog_and_broadcasts(tmp_path: Path) -> None:
    with (
        notify_socket(tmp_path) as notify,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as uav,
    ):
        uav.bind(("127.0.0.1", 0))
        uav.settimeout(10.0)
        config = _emulator_config(tmp_path, uav.getsockname()[1])
        env = {
            **os.environ,
            "NOTIFY_SOCKET": str(tmp_path / "notify"),
            "WATCHDOG_USEC": "400000",  # WatchdogSec=0.4s: fed every 0.2 s
        }
        process = subprocess.Popen(
            [sys.executable, "-m", "rover_link", "daemon", "--config", str(config)],
            env=env,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            packet, _ = uav.recvfrom(2048)  # the flag reaches a UAV on loopback
            assert packet
            messages: list[str] = []
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                messages += _drain(notify)
                if sum(m == "WATCHDOG=1" for m in messages) >= 3:
                    break
                time.sleep(0.05)
            assert messages[0].startswith("READY=1\nSTATUS=broadcasting over udp")
            assert sum(m == "WATCHDOG=1" for m in messages) >= 3
            assert any(m.startswith("STATUS=unsafe") and "rover state stale" in m for m in messages)
            process.send_signal(signal.SIGTERM)
            assert process.wait(timeout=10) == 0
        finally:
            stderr = _stop(process)
        assert "STOPPING=1" in _drain(notify)
        assert "rover-link daemon: stopped" in stderr


class StallingSource(RoverSource):
    """A rover source whose read hangs, ignoring its timeout, while ``stalled`` is set."""

    def __init__(self) -> None:
        self.stalled = asyncio.Event()
        self.released = asyncio.Event()
        self.closed = False

    async def next_state(self, timeout_s: float) -> RoverState | None:
        if self.stalled.is_set():
            await self.released.wait()  # a wedged driver: no timeout honoured
            self.stalled.clear()
            self.released.clear()
        await asyncio.sleep(min(timeout_s, 0.05))
        return None

    async def close(self) -> None:
        self.closed = True


@pytest.mark.asyncio
async def test_a_stalled_loop_stops_the_watchdog_pings_until_it_recovers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(daemon, "LOOP_STALL_S", 1.0)
    with notify_socket(tmp_path) as notify, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as uav:
        uav.bind(("127.0.0.1", 0))
        monkeypatch.setenv("NOTIFY_SOCKET", str(tmp_path / "notify"))
        monkeypatch.setenv("WATCHDOG_USEC", "200000")  # fed every 0.1 s while healthy
        config = load_config(_emulator_config(tmp_path, uav.getsockname()[1]))
        source = StallingSource()

        async def open_source(settings: RoverSettings, clock: object) -> RoverSource:
            return source

        loop = asyncio.get_running_loop()
        received: list[tuple[float, str]] = []

        async def collect(duration_s: float) -> list[tuple[float, str]]:
            start = len(received)
            end = loop.time() + duration_s
            while loop.time() < end:
                received.extend((loop.time(), m) for m in _drain(notify))
                await asyncio.sleep(0.02)
            return received[start:]

        def pings(messages: list[tuple[float, str]]) -> int:
            return sum(m == "WATCHDOG=1" for _, m in messages)

        stop = asyncio.Event()
        runner = asyncio.create_task(daemon.run_daemon(config, stop, open_source=open_source))
        try:
            healthy = await collect(1.5)
            assert healthy[0][1].startswith("READY=1")
            assert pings(healthy) >= 5

            source.stalled.set()
            await collect(daemon.LOOP_STALL_S + 0.5)  # the stall is noticed within LOOP_STALL_S
            starved = await collect(1.5)
            assert pings(starved) == 0, "a stalled loop must not feed the watchdog"
            assert any("stalled: follow-rover" in m for _, m in received)

            source.released.set()
            recovered = await collect(1.0)
            assert pings(recovered) >= 3, "pings resume once every loop comes round again"
        finally:
            stop.set()
            await asyncio.wait_for(runner, 10.0)
        assert source.closed
        assert any(m == "STOPPING=1" for _, m in await collect(0.1))


def _daemon_with_state(tmp_path: Path, run_dir: Path) -> Path:
    """The emulator example plus a schedule file and the operator's control socket."""
    config = _emulator_config(tmp_path, 9)
    text = config.read_text().replace(
        "landing_timeout_s = 60",
        f'landing_timeout_s = 60\nstate_file = "{tmp_path / "schedule.json"}"',
    )
    config.write_text(text + f'\n[control]\nsocket = "{run_dir / "control.sock"}"\n')
    return config


def _wait_until_listening(path: Path, timeout_s: float = 10.0) -> None:
    """Until a connect succeeds (a killed daemon leaves its socket file behind)."""
    deadline = time.monotonic() + timeout_s
    while True:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
            try:
                probe.connect(str(path))
                return
            except OSError:
                assert time.monotonic() < deadline, f"{path}: nobody listening"
        time.sleep(0.05)


def test_engage_over_the_control_socket_survives_a_killed_daemon(tmp_path: Path) -> None:
    run_dir = Path(tempfile.mkdtemp(prefix="cl-", dir="/tmp"))  # AF_UNIX paths end at 108 bytes
    try:
        config = _daemon_with_state(tmp_path, run_dir)
        sock = run_dir / "control.sock"
        refused = _run_cli("engage", "--config", str(config), "1")
        assert (refused.returncode, refused.stdout) == (1, "")
        assert "no such socket (is the rover daemon running?)" in refused.stderr
        for attempt in range(2):
            process = subprocess.Popen(
                [sys.executable, "-m", "rover_link", "daemon", "--config", str(config)],
                stderr=subprocess.PIPE,
                text=True,
            )
            try:
                _wait_until_listening(sock)
                assert stat.S_IMODE(sock.stat().st_mode) == 0o660
                if attempt == 0:
                    engaged = _run_cli("engage", "--config", str(config), "2", "1")
                    assert (engaged.returncode, engaged.stdout) == (0, "engaged: 1 2\n")
                    unknown = _run_cli("engage", "--config", str(config), "7")
                    assert unknown.returncode == 2
                    assert "UAV ids [7] are not in [queue] uav_ids [1, 2]" in unknown.stderr
                    process.kill()  # no clean shutdown: the schedule must already be on disk
                    process.wait(timeout=10)
                    continue
                shown = _run_cli("engaged", "--config", str(config))
                assert (shown.returncode, shown.stdout) == (0, "engaged: 1 2\n")
                off = _run_cli("disengage", "--config", str(config))
                assert (off.returncode, off.stdout) == (0, "engaged: nobody\n")
                process.send_signal(signal.SIGTERM)
                assert process.wait(timeout=10) == 0
            finally:
                stderr = _stop(process)
        assert "schedule restored from" in stderr and "engaged [1, 2]" in stderr
        assert not sock.exists()
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)


def test_an_unreadable_schedule_is_set_aside_and_the_daemon_starts_afresh(tmp_path: Path) -> None:
    config = load_config(_daemon_with_state(tmp_path, tmp_path))
    assert config.queue.state_file is not None
    config.queue.state_file.write_text('{"version": 1, "uav_ids": "all"}')
    assert daemon.restored_schedule(config) is None
    assert not config.queue.state_file.exists()
    assert config.queue.state_file.with_name("schedule.json.corrupt").exists()


def test_the_route_policy_is_accepted_and_without_a_route_acts_as_straight_only(
    tmp_path: Path,
) -> None:
    """Without [route] (README, Landing policy) no window goes out."""
    from rover_link.coordinator import RoverCoordinator
    from rover_link.messages import RoverState

    path = _emulator_config(tmp_path, 47999)
    text = path.read_text().replace(
        "[landing]", '[landing]\npolicy = "route"\nmin_window_s = 2.0', 1
    )
    text = text.replace('policy = "straight-only"\n', "", 1).replace('policy = "always"\n', "", 1)
    path.write_text(text)
    config = load_config(path)
    assert config.landing.policy == "route" and config.landing.min_window_s == 2.0
    coordinator = RoverCoordinator(config.landing, [1], landing_timeout_s=60.0)
    turning = RoverState(0.0, (0, 0, 0.4), (1, 0, 0), (0, 0, 0), 0.0, 0.5)
    coordinator.on_rover_state(turning, 0.0)
    flag = coordinator.tick(0.0)
    assert flag.window is None and not flag.safe


class RouteSource(RoverSource):
    """A rover driving its first leg, 30 m along x at 5 m/s, as its source reports it."""

    def __init__(self) -> None:
        self.t_s = 0.0

    async def next_state(self, timeout_s: float) -> RoverState | None:
        await asyncio.sleep(0.02)
        self.t_s += 0.02
        x = 5.0 * self.t_s
        return RoverState(self.t_s, (x, 0.0, 0.4), (5.0, 0.0, 0.0), (0, 0, 0), 0.0, 0.0)

    async def close(self) -> None:
        pass


@pytest.mark.asyncio
async def test_the_daemon_broadcasts_the_window_of_its_configured_route(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _emulator_config(tmp_path, 9)
    text = path.read_text().replace('policy = "always"', 'policy = "route"', 1)
    path.write_text(text + "\n[route]\npoints = [[0, 0], [30, 0], [30, 10], [60, 10]]\n")
    config = load_config(path)
    sent: list = []
    encode = RoverLinkCodec.encode_flag

    def spy(self: RoverLinkCodec, flag):  # type: ignore[no-untyped-def]
        sent.append(flag)
        return encode(self, flag)

    monkeypatch.setattr(RoverLinkCodec, "encode_flag", spy)

    async def open_source(settings: RoverSettings, clock: object) -> RoverSource:
        return RouteSource()

    stop = asyncio.Event()
    runner = asyncio.create_task(daemon.run_daemon(config, stop, open_source=open_source))
    try:
        await asyncio.sleep(1.5)
    finally:
        stop.set()
        await asyncio.wait_for(runner, 10.0)
    windows = [f.window for f in sent if f.window is not None]
    assert windows, "no window went out"
    # 30 m leg, 1 m corner radius: 29 m of straight from x = 0, at 5 m/s.
    assert all(0.0 < w.straight_left_s < 29.0 / 5.0 + 0.2 for w in windows)
    assert windows[-1].straight_left_s < windows[0].straight_left_s
