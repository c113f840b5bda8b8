"""systemd integration for both services: READY, STATUS, a watchdog fed only while healthy, logs.

With ``Type=notify`` and ``WatchdogSec=``, systemd restarts a service whose
watchdog is not fed. Feeding it from a timer alone would only prove the
event loop runs; we feed it only when the service reports its own pipeline
healthy, so a companion whose camera or autopilot link died, or a rover
daemon whose link or rover source stalled, is restarted rather than left
running on. Outside systemd (no NOTIFY_SOCKET) every call is a no-op. Lives
in ``rover_link`` so the rover daemon and the companion share it without the
rover importing the companion.

Logging: journald reads a service's stderr line by line and takes a leading
``<N>`` as the syslog priority (``SyslogLevelPrefix=yes``, its default), and it
stamps the time itself. So under systemd (``JOURNAL_STREAM`` set) each record
is one line ``<N>logger: message`` and ``journalctl -p warning`` filters by
level; in a terminal the same line reads ``LEVEL logger: message``. Multi-line
messages and tracebacks are folded into that one line so one event is one
journal entry.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable
from typing import TextIO

import sdnotify

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")

# logging level -> syslog priority (sd-daemon.h: SD_ERR 3, SD_WARNING 4, SD_INFO 6, SD_DEBUG 7)
_SYSLOG_PRIORITY = {
    logging.CRITICAL: 2,
    logging.ERROR: 3,
    logging.WARNING: 4,
    logging.INFO: 6,
    logging.DEBUG: 7,
}


def watchdog_interval_s(default_s: float = 1.0) -> float:
    """Half of systemd's WatchdogSec (from WATCHDOG_USEC), the usual feeding period."""
    usec = os.environ.get("WATCHDOG_USEC")
    if not usec:
        return default_s
    try:
        return max(0.05, int(usec) / 2e6)
    except ValueError:
        return default_s


class OneLineFormatter(logging.Formatter):
    """One record, one line: journald would split a multi-line record into several entries."""

    def __init__(self, journal: bool) -> None:
        super().__init__(
            "%(name)s: %(message)s" if journal else "%(levelname)s %(name)s: %(message)s"
        )
        self.journal = journal

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record).rstrip("\n").replace("\n", " | ")
        if not self.journal:
            return text
        priority = _SYSLOG_PRIORITY.get(record.levelno)
        if priority is None:  # a custom level: the nearest standard one at or below it
            below = [lvl for lvl in _SYSLOG_PRIORITY if lvl <= record.levelno]
            priority = _SYSLOG_PRIORITY[max(below)] if below else 7
        return f"<{priority}>{text}"


def configure_logging(level: str = "INFO", stream: TextIO | None = None) -> None:
    """Root logging for a service entry point: one line per event, journald priorities."""
    handler = logging.StreamHandler(stream if stream is not None else sys.stderr)
    handler.setFormatter(OneLineFormatter(journal=bool(os.environ.get("JOURNAL_STREAM"))))
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(level)


class ServiceHealth:
    """The service's side of sd_notify: READY once, then WATCHDOG=1 only on healthy ticks.

    ``tick`` may be called at any rate (the rover daemon calls it every
    broadcast cycle); the watchdog is fed at most every ``feed_interval_s``
    (half of WatchdogSec by default) and STATUS is sent only when it changes,
    so a 10 Hz loop does not flood PID 1.
    """

    def __init__(
        self,
        feed_interval_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.enabled = bool(os.environ.get("NOTIFY_SOCKET"))
        self._notifier = sdnotify.SystemdNotifier() if self.enabled else None
        self.watchdog_enabled = bool(os.environ.get("WATCHDOG_USEC"))
        self.feed_interval_s = (
            feed_interval_s if feed_interval_s is not None else watchdog_interval_s()
        )
        self._clock = clock
        self._last_fed_s: float | None = None
        self._last_status: str | None = None
        self.fed = 0
        self.starved = 0

    def _send(self, state: str) -> None:
        if self._notifier is not None:
            self._notifier.notify(state)

    def ready(self, status: str = "running") -> None:
        self._last_status = status
        self._send(f"READY=1\nSTATUS={status}")

    def status(self, text: str) -> None:
        if text != self._last_status:
            self._last_status = text
            self._send(f"STATUS={text}")

    def tick(self, healthy: bool, status: str | None = None) -> None:
        """Feed the watchdog if ``healthy``; otherwise let it starve (systemd will restart us)."""
        if status is not None:
            self.status(status)
        if not healthy:
            self.starved += 1
            self._last_fed_s = None  # feed at once when health returns
            return
        now = self._clock()
        if self._last_fed_s is not None and now - self._last_fed_s < self.feed_interval_s:
            return
        self._last_fed_s = now
        self.fed += 1
        self._send("WATCHDOG=1")

    def stopping(self) -> None:
        self._send("STOPPING=1")

    def close(self) -> None:
        """Close the notify socket (sdnotify never does); safe to call twice."""
        notifier, self._notifier = self._notifier, None
        sock = getattr(notifier, "socket", None)
        if sock is not None:
            sock.close()
