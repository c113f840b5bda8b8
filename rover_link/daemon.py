"""``rover-link daemon --config FILE.toml``: the rover service's asyncio shell.

All decisions live in ``RoverCoordinator``; this module only wires it to the
world: the rover source feeds it states, the link feeds it UAV status, and a
fixed-rate loop broadcasts flag + queue (+ the rover's state when a new one
arrived) and feeds the systemd watchdog. Three tasks on one loop; SIGTERM or
SIGINT stops them, closes the link and the source, and returns 0 in bounded
time. Exit status 2 for a config that does not validate, 1 when the link or
the source cannot be opened or a task fails.

Health, which alone feeds the watchdog: the link accepted the last broadcast,
and each of the three loops came round within ``LOOP_STALL_S``. Every loop
waits on the outside world with a timeout (``RECV_POLL_S``), so a loop that
does not come round is stuck in a read that ignores its timeout, a wedged
driver or a bug; systemd then restarts the daemon, and the UAVs, hearing no
flag, hold. A rover state that is merely stale is no stall (the autopilot may
be off): the flag says unsafe and STATUS says why, but the watchdog is fed.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import replace
from pathlib import Path

from rover_link.codec import (
    MAX_UAV_ID,
    ROVER_SEQ_BITS,
    FrameAssembler,
    RoverLinkCodec,
    SequenceCounter,
)
from rover_link.control_socket import ControlError, ControlServer, send_request
from rover_link.coordinator import RoverCoordinator
from rover_link.coordinator_state import (
    CoordinatorState,
    StateFileError,
    load_state,
    save_state,
    set_aside,
)
from rover_link.daemon_config import (
    ConfigError,
    DaemonConfig,
    RoverSettings,
    check_config,
    load_config,
    route_path,
)
from rover_link.key_files import generate
from rover_link.messages import RoverState, UavStatus
from rover_link.route_tracker import RouteTracker, TrackerSettings
from rover_link.rover_sources import RoverSource, open_rover_source
from rover_link.systemd_health import LOG_LEVELS, ServiceHealth, configure_logging
from rover_link.transports.base import Transport, TransportError, transport_class
from rover_link.version import version_text

log = logging.getLogger("rover_link.daemon")

RECV_POLL_S = 0.5
LOOP_STALL_S = 4 * RECV_POLL_S
SHUTDOWN_TIMEOUT_S = 3.0
EXIT_BAD_CONFIG = 2
EXIT_FAILED = 1

__all__ = ["check_config", "main", "run_daemon"]

Clock = Callable[[], float]
SourceOpener = Callable[[RoverSettings, Clock], Awaitable[RoverSource]]
LOOPS = ("hear-uavs", "follow-rover", "broadcast")


def route_tracker(config: DaemonConfig) -> RouteTracker | None:
    """The rover's place on its ``[route]``, where the policy uses it ("route"): other
    policies send no window, so their UAVs land as they always did."""
    route = config.route
    if route is None or config.landing.policy != "route":
        return None
    settings = TrackerSettings(max_off_route_m=route.max_off_route_m)
    return RouteTracker(route_path(route), route.bounds, settings)


class _Shell:
    """The three loops around one coordinator, sharing one clock."""

    def __init__(
        self,
        config: DaemonConfig,
        coordinator: RoverCoordinator,
        link: Transport,
        source: RoverSource,
        clock: Clock,
    ) -> None:
        self.config = config
        self.coordinator = coordinator
        self.link = link
        self.source = source
        self.clock = clock
        self.codec = RoverLinkCodec()
        self.assembler = FrameAssembler(config.link.max_age_s, self.codec)
        self.rover_seq = SequenceCounter(ROVER_SEQ_BITS)
        self.health = ServiceHealth()
        self._last_sent_rover: RoverState | None = None
        self._send_failing = False
        self._saved: CoordinatorState | None = None
        self._save_failing = False
        now = asyncio.get_running_loop().time()
        self._came_round_s = dict.fromkeys(LOOPS, now)
        self._stalled: tuple[str, ...] = ()
        self.route = route_tracker(config)

    def _came_round(self, name: str) -> None:
        """A loop finished one turn (on the event loop's clock: liveness, not the caller's)."""
        self._came_round_s[name] = asyncio.get_running_loop().time()

    def stalled_loops(self) -> tuple[str, ...]:
        now = asyncio.get_running_loop().time()
        return tuple(n for n, t in self._came_round_s.items() if now - t > LOOP_STALL_S)

    async def hear_uavs(self) -> None:
        while True:
            self._came_round("hear-uavs")
            try:
                frame = await self.link.recv(RECV_POLL_S)
            except TransportError as exc:
                log.warning("link: receive failed: %s", exc)
                await asyncio.sleep(RECV_POLL_S)
                continue
            if frame is None:
                continue
            now = self.clock()
            message = self.assembler.feed(frame, now)
            if isinstance(message, UavStatus):
                self.coordinator.on_status(message, now)
                self._log_events()
                self.keep_schedule()

    def keep_schedule(self) -> None:
        """Write the schedule to the state file when it changed (the timeout clock: per second).

        Changes are rare (a clearance, a landing, an engage), so this writes a few
        times per landing, never per cycle; a failing write is logged once and the
        daemon carries on: the flag matters more than the file.
        """
        path = self.config.queue.state_file
        if path is None:
            return
        state = self.coordinator.snapshot()
        if self._saved is not None and _same_schedule(state, self._saved):
            return
        try:
            save_state(path, state)
        except OSError as exc:
            if not self._save_failing:
                log.error("schedule not saved to %s (logged once): %s", path, exc.strerror or exc)
            self._save_failing = True
            return
        self._save_failing = False
        self._saved = state

    def on_control(self, command: str, uav_ids: tuple[int, ...]) -> tuple[int, ...]:
        """An operator's request from the control socket; ValueError refuses it."""
        now = self.clock()
        if command == "engage":
            self.coordinator.engage(uav_ids, now)
        elif command == "disengage":
            self.coordinator.disengage(uav_ids or self.coordinator.engaged, now)
        self._log_events()
        self.keep_schedule()
        return self.coordinator.engaged

    async def follow_rover(self) -> None:
        while True:
            self._came_round("follow-rover")
            state = await self.source.next_state(RECV_POLL_S)
            if state is not None:
                window = None if self.route is None else self.route.window(state)
                self.coordinator.on_rover_state(state, self.clock(), window)

    async def broadcast(self) -> None:
        loop = asyncio.get_running_loop()
        period_s = 1.0 / self.config.rate_hz
        next_s = loop.time()
        while True:
            self._came_round("broadcast")
            await self._broadcast_once()
            next_s += period_s
            delay = next_s - loop.time()
            if delay < -period_s:
                next_s = loop.time()  # fell far behind (suspended?): do not burst to catch up
            await asyncio.sleep(max(0.0, delay))

    async def _broadcast_once(self) -> None:
        now = self.clock()
        flag = self.coordinator.tick(now)
        self._log_events()
        self.keep_schedule()
        frames = self.codec.encode_flag(flag)
        rover = self.coordinator.rover_state(now)
        if rover is not None and rover is not self._last_sent_rover:
            try:
                frames += self.codec.encode_rover_state(rover, self.rover_seq.next())
                self._last_sent_rover = rover
            except ValueError as exc:
                log.warning("rover state not sent: %s", exc)
        try:
            await self.link.send_all(frames)
        except TransportError as exc:
            if not self._send_failing:
                log.error("link: broadcast failed (logged once until it recovers): %s", exc)
            self._send_failing = True
        else:
            if self._send_failing:
                log.info("link: broadcasting again")
            self._send_failing = False
        stalled = self.stalled_loops()
        if stalled != self._stalled:
            if stalled:
                log.error("stalled (watchdog no longer fed): %s", ", ".join(stalled))
            else:
                log.info("all loops running again")
            self._stalled = stalled
        rover_note = "rover fresh" if rover is not None else "rover state stale"
        status = f"{'safe' if flag.safe else 'unsafe'}, cleared {flag.cleared_uav_id}, {rover_note}"
        if self._send_failing:
            status = f"link failing; {status}"
        if stalled:
            status = f"stalled: {', '.join(stalled)}; {status}"
        self.health.tick(not self._send_failing and not stalled, status)

    def _log_events(self) -> None:
        for event in self.coordinator.drain_events():
            log.info("uav %d: %s", event.uav_id, event.what)


def _same_schedule(a: CoordinatorState, b: CoordinatorState) -> bool:
    """Equal but for the flag's seq (rises every cycle) and the timeout clock's fraction."""
    same_clock = int(a.cleared_safe_s) == int(b.cleared_safe_s)
    return same_clock and replace(b, cleared_safe_s=a.cleared_safe_s, seq=a.seq) == a


def restored_schedule(config: DaemonConfig) -> CoordinatorState | None:
    """The schedule the last run left, or ``None`` (none kept, none yet, or set aside)."""
    path = config.queue.state_file
    if path is None:
        return None
    try:
        state = load_state(path)
    except StateFileError as exc:
        try:
            aside = set_aside(path)
        except OSError:
            log.error("schedule not restored: %s; starting afresh", exc)
        else:
            log.error("schedule not restored: %s; kept as %s, starting afresh", exc, aside)
        return None
    if state is not None:
        log.info(
            "schedule restored from %s: queue %s, landed %s, engaged %s",
            path,
            list(state.waiting),
            list(state.landed_order),
            list(state.engaged),
        )
    return state


async def run_daemon(
    config: DaemonConfig,
    stop: asyncio.Event,
    clock: Clock = time.monotonic,
    open_source: SourceOpener = open_rover_source,
) -> None:
    """Run until ``stop`` is set; every task ended and everything closed on return.

    ``open_source`` is where the rover's motion comes from; tests pass a source
    of their own (one that stalls, say) through the same interface.
    """
    coordinator = RoverCoordinator(
        config.landing,
        config.queue.uav_ids,
        config.queue.landing_timeout_s,
        rover_max_age_s=config.rover.max_age_s,
        restored=restored_schedule(config),
    )
    link = await transport_class(config.link.transport).open(config.link.settings)
    try:
        source = await open_source(config.rover, clock)
    except BaseException:
        await link.close()
        raise
    shell = _Shell(config, coordinator, link, source, clock)
    control: ControlServer | None = None
    if config.control.socket is not None:
        control = ControlServer(config.control.socket, shell.on_control)
        try:
            await control.start()
        except OSError as exc:
            await source.close()
            await link.close()
            raise TransportError(f"control socket {config.control.socket}: {exc}") from exc
    tasks = [
        asyncio.create_task(shell.hear_uavs(), name="hear-uavs"),
        asyncio.create_task(shell.follow_rover(), name="follow-rover"),
        asyncio.create_task(shell.broadcast(), name="broadcast"),
    ]
    stopper = asyncio.create_task(stop.wait(), name="stop")
    log.info(
        "rover-link daemon: %s link, rover from %s, uavs %s, broadcasting at %.1f Hz",
        config.link.transport,
        config.rover.source,
        list(config.queue.uav_ids),
        config.rate_hz,
    )
    shell.health.ready(f"broadcasting over {config.link.transport}")
    try:
        await asyncio.wait([stopper, *tasks], return_when=asyncio.FIRST_COMPLETED)
    finally:
        shell.health.stopping()
        shell.health.close()
        log.info("rover-link daemon: stopping")
        for task in [stopper, *tasks]:
            task.cancel()
        # Bounded: a task that swallowed its cancellation must not hold up the exit.
        _, stuck = await asyncio.wait([stopper, *tasks], timeout=SHUTDOWN_TIMEOUT_S)
        for task in stuck:
            log.error("task %s did not stop when cancelled", task.get_name())
        results = [
            t.exception() if not t.cancelled() and t.exception() else None
            for t in [stopper, *tasks]
            if t.done()
        ]
        if control is not None:
            await control.close()
        with contextlib.suppress(TransportError, OSError):
            await asyncio.wait_for(source.close(), SHUTDOWN_TIMEOUT_S)
        with contextlib.suppress(TransportError, OSError):
            await asyncio.wait_for(link.close(), SHUTDOWN_TIMEOUT_S)
    failures = [r for r in results if isinstance(r, BaseException)]
    failures = [r for r in failures if not isinstance(r, asyncio.CancelledError)]
    if failures:
        raise failures[0]


async def _serve(config: DaemonConfig) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(signum, stop.set)
    try:
        await run_daemon(config, stop)
    finally:
        for signum in (signal.SIGTERM, signal.SIGINT):
            loop.remove_signal_handler(signum)
    log.info("rover-link daemon: stopped")


def _load(path: str) -> DaemonConfig | None:
    """The validated config, or ``None`` after logging every problem (one line each)."""
    try:
        return load_config(path)
    except ConfigError as exc:
        for line in exc.errors:
            log.error("%s", line)
        return None


def check_config_command(path: str) -> int:
    """``check-config``: validate only (ExecStartPre); opens no link, no source, no socket."""
    if _load(path) is None:
        return EXIT_BAD_CONFIG
    log.info("%s: ok", path)
    return 0


def daemon_command(path: str) -> int:
    """``daemon``: validate, then serve until SIGTERM/SIGINT; the exit status for systemd."""
    config = _load(path)
    if config is None:
        return EXIT_BAD_CONFIG
    try:
        asyncio.run(_serve(config))
    except (TransportError, OSError, ValueError) as exc:
        log.error("rover-link daemon: %s", exc)
        return EXIT_FAILED
    except Exception:
        log.exception("rover-link daemon: failed")
        return EXIT_FAILED
    return 0


def control_command(path: str, command: str, uav_ids: Sequence[int]) -> int:
    """``engage`` / ``disengage`` / ``engaged``: ask the running daemon over its control socket."""
    config = _load(path)
    if config is None:
        return EXIT_BAD_CONFIG
    if config.control.socket is None:
        log.error("%s: no [control] socket: this daemon takes no operator commands", path)
        return EXIT_BAD_CONFIG
    unknown = sorted(set(uav_ids) - set(config.queue.uav_ids))
    if unknown:
        known = list(config.queue.uav_ids)
        log.error("%s: UAV ids %s are not in [queue] uav_ids %s", path, unknown, known)
        return EXIT_BAD_CONFIG
    try:
        engaged = send_request(config.control.socket, command, uav_ids)
    except ControlError as exc:
        log.error("rover-link %s: %s", command, exc)
        return EXIT_FAILED
    print(f"engaged: {' '.join(map(str, engaged)) if engaged else 'nobody'}")
    return 0


def keygen_command(directory: str, rover: bool, uav_ids: Sequence[int], next_keys: bool) -> int:
    """``keygen``: new keys for this rover and its UAVs (see ``key_files``); never overwrites."""
    if not rover and not uav_ids:
        log.error("rover-link keygen: nothing to make: give --rover and/or --uav ID ...")
        return EXIT_BAD_CONFIG
    try:
        made = generate(Path(directory), rover, uav_ids, next_keys)
    except (FileExistsError, OSError) as exc:
        log.error("rover-link keygen: %s", exc)
        return EXIT_BAD_CONFIG
    for path in made:
        print(path)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rover-link",
        description="coopland's rover side: the landing-schedule daemon (a systemd service), "
        "its config check and the operator's engage commands",
    )
    parser.add_argument("--version", action="version", version=version_text("rover-link"))
    parser.add_argument(
        "--log-level", default="INFO", choices=LOG_LEVELS, help="least severe level logged"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    keygen = sub.add_parser(
        "keygen",
        help="make this fleet's link keys (rover.key/.pub, uav-<id>.key)",
        description="Make new random link keys in DIR, mode 0600 (rover.pub 0644); never "
        "overwrites a key. Copy rover.pub and uav-<id>.key to UAV <id>; keep rover.key on the "
        "rover. --next makes the keys of a rotation (rover.next.key, uav-<id>.next.key).",
    )
    keygen.add_argument("--dir", required=True, help="where the key files go")
    keygen.add_argument("--rover", action="store_true", help="the rover's signing key pair")
    keygen.add_argument(
        "--uav", nargs="+", default=[], type=_uav_id, metavar="UAV_ID", help="UAVs' keys"
    )
    keygen.add_argument("--next", action="store_true", help="keys for a rotation (*.next.*)")
    keygen.add_argument(
        "--log-level", default=argparse.SUPPRESS, choices=LOG_LEVELS, help=argparse.SUPPRESS
    )
    for name, text in (
        ("daemon", "run the rover daemon (the systemd service)"),
        ("check-config", "validate a config file and exit: 0 good, 2 bad"),
        ("engage", "engage these UAVs (the rover's flag tells them; their companions fly)"),
        ("disengage", "disengage these UAVs (without ids: every engaged UAV)"),
        ("engaged", "print who is engaged"),
    ):
        command = sub.add_parser(name, help=text, description=text)
        command.add_argument("--config", required=True, help="the daemon's TOML config")
        command.add_argument(
            "--log-level", default=argparse.SUPPRESS, choices=LOG_LEVELS, help=argparse.SUPPRESS
        )
        if name in ("engage", "disengage"):
            command.add_argument(
                "uav_ids",
                nargs="+" if name == "engage" else "*",
                type=_uav_id,
                metavar="UAV_ID",
                help="UAV ids of [queue] uav_ids",
            )
    return parser


def _uav_id(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= MAX_UAV_ID:
        raise argparse.ArgumentTypeError(f"expected a UAV id in 1..{MAX_UAV_ID}, got {text!r}")
    return int(text)


def main(argv: Sequence[str] | None = None) -> int:
    """``rover-link COMMAND --config FILE [UAV_ID...]``; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: 2 for bad usage, 0 for --help
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_CONFIG
    configure_logging(args.log_level)
    if args.command == "check-config":
        return check_config_command(args.config)
    if args.command == "keygen":
        return keygen_command(args.dir, args.rover, args.uav, args.next)
    if args.command in ("engage", "disengage", "engaged"):
        command = "status" if args.command == "engaged" else args.command
        return control_command(args.config, command, getattr(args, "uav_ids", ()))
    return daemon_command(args.config)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
