"""The service's log lines into its flight log (``foxglove.Log`` on ``/log``).

Why: what the service decided and why (offboard started, the rover link
lost, a watchdog hold) is said in its log lines; in the flight log they sit
on the same clock as the cycles, so Foxglove's Log panel shows them beside
the plots of the moment they explain.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING

from companion.messages import ModeTransition

if TYPE_CHECKING:
    from companion.flight_log.recorder import FlightRecorder

_OWN_LOGGER = "companion.flight_log"


class LogLineHandler(logging.Handler):
    """A ``logging.Handler`` writing each record to ``recorder`` at ``clock()`` (the log clock).

    The recorder's own complaints (a full disk) are not fed back into it.
    """

    def __init__(
        self, recorder: FlightRecorder, clock: Callable[[], float], level: int = logging.INFO
    ) -> None:
        super().__init__(level)
        self.recorder = recorder
        self.clock = clock

    def emit(self, record: logging.LogRecord) -> None:
        if record.name.startswith(_OWN_LOGGER) or not self.recorder.recording:
            return
        self.recorder.record_log_line(record, self.clock())


def transition_record(transition: ModeTransition) -> logging.LogRecord:
    """The line the service logs for an automaton switch, for logs no service wrote (fast mode)."""
    return logging.LogRecord(
        "companion.landing",
        logging.INFO,
        __file__,
        0,
        "uav %d: mode %s -> %s: %s",
        (
            transition.uav_id,
            transition.from_mode.value,
            transition.to_mode.value,
            transition.reason,
        ),
        None,
    )
