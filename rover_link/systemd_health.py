"""systemd integration for both services: READY, STATUS and a watchdog fed only while healthy.

With ``Type=notify`` and ``WatchdogSec=``, systemd restarts a service whose
watchdog is not fed. Feeding it from a timer alone would only prove the
event loop runs; we feed it only when the service reports its own pipeline
healthy, so a companion whose camera or autopilot link died is restarted
rather than left flying on. Outside systemd (no NOTIFY_SOCKET) every call is
a no-op. Lives in ``rover_link`` so the rover daemon and the companion share
it without the rover importing the companion.
"""

from __future__ import annotations

import os

import sdnotify


def watchdog_interval_s(default_s: float = 1.0) -> float:
    """Half of systemd's WatchdogSec (from WATCHDOG_USEC), the usual feeding period."""
    usec = os.environ.get("WATCHDOG_USEC")
    if not usec:
        return default_s
    try:
        return max(0.05, int(usec) / 2e6)
    except ValueError:
        return default_s


class ServiceHealth:
    def __init__(self) -> None:
        self.enabled = bool(os.environ.get("NOTIFY_SOCKET"))
        self._notifier = sdnotify.SystemdNotifier() if self.enabled else None
        self.watchdog_enabled = bool(os.environ.get("WATCHDOG_USEC"))
        self.fed = 0
        self.starved = 0

    def _send(self, state: str) -> None:
        if self._notifier is not None:
            self._notifier.notify(state)

    def ready(self, status: str = "running") -> None:
        self._send(f"READY=1\nSTATUS={status}")

    def status(self, text: str) -> None:
        self._send(f"STATUS={text}")

    def tick(self, healthy: bool, status: str | None = None) -> None:
        """Feed the watchdog if ``healthy``; otherwise let it starve (systemd will restart us)."""
        if healthy:
            self.fed += 1
            self._send("WATCHDOG=1" if status is None else f"WATCHDOG=1\nSTATUS={status}")
        else:
            self.starved += 1
            if status is not None:
                self.status(status)

    def stopping(self) -> None:
        self._send("STOPPING=1")
