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

from rover_link.codec import ROVER_SEQ_BITS, FrameAssembler, RoverLinkCodec, SequenceCounter
from rover_link.coordinator import RoverCoordinator
from rover_link.daemon_config import (
    ConfigError,
    DaemonConfig,
    RoverSettings,
    check_config,
    load_config,
)
from rover_link.messages import RoverState, UavStatus
from rover_link.rover_sources import RoverSource, open_rover_source
from rover_link.systemd_health import LOG_LEVELS, ServiceHealth, configure_logging
from rover_link.transports.base import Transport, TransportError, transport_class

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
        now = asyncio.get_running_loop().time()
        self._came_round_s = dict.fromkeys(LOOPS, now)
        self._stalled: tuple[str, ...] = ()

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

    async def follow_rover(self) -> None:
        while True:
            self._came_round("follow-rover")
            state = await self.source.next_state(RECV_POLL_S)
            if state is not None:
                self.coordinator.on_rover_state(state, self.clock())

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
    )
    link = await transport_class(config.link.transport).open(config.link.settings)
    try:
        source = await open_source(config.rover, clock)
    except BaseException:
        await link.close()
        raise
    shell = _Shell(config, coordinator, link, source, clock)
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rover-link", description="coopland rover daemon (SPEC §5.2)"
    )
    parser.add_argument(
        "--log-level", default="INFO", choices=LOG_LEVELS, help="least severe level logged"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, text in (
        ("daemon", "run the rover daemon (the systemd service)"),
        ("check-config", "validate a config file and exit: 0 good, 2 bad"),
    ):
        command = sub.add_parser(name, help=text, description=text)
        command.add_argument("--config", required=True, help="the daemon's TOML config")
        command.add_argument(
            "--log-level", default=argparse.SUPPRESS, choices=LOG_LEVELS, help=argparse.SUPPRESS
        )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``rover-link {daemon,check-config} --config FILE``; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: 2 for bad usage, 0 for --help
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_CONFIG
    configure_logging(args.log_level)
    if args.command == "check-config":
        return check_config_command(args.config)
    return daemon_command(args.config)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
