"""The service's flight log and live view, from ``[log]`` and ``[live]``.

Why here and not in the flight service: what the service records is
decided once at start-up from the config (where, how much to keep, whether
to serve it live), and none of it may stop a flight — a folder that cannot
be written, a pruning error or a live view that cannot start is one log
line and the flight goes on.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

from companion.flight_log import FlightRecorder
from companion.flight_log.retention import Retention, prune
from companion.service.config import ServiceConfig

if TYPE_CHECKING:
    from companion.flight_log.live_view import LiveView

log = logging.getLogger("companion.service")

SERVICE_LOG_CLOCK = (
    "monotonic: CLOCK_MONOTONIC in s since the companion service started "
    "(log time = each cycle's telemetry stamp)"
)
RESERVE_BYTES = 50_000_000
"""Room kept free for the flight about to start when pruning (about 15 min at 5 JPEG frames/s)."""


def _live_view(config: ServiceConfig) -> LiveView | None:
    """The live view ``[live]`` asks for (the SDK is imported only then)."""
    settings = config.live
    if not settings.enabled:
        return None
    from companion.flight_log.live_view import LiveView, LiveViewError

    try:
        return LiveView(settings.host, settings.port, name=f"coopland uav{config.mission.uav_id}")
    except LiveViewError as error:
        log.error("live view off: %s; the flight continues", error)
        return None


def flight_recorder(config: ServiceConfig) -> FlightRecorder | None:
    """This run's log from ``[log]`` (and live view from ``[live]``); None with neither.

    One file per run, named by its start, after older logs are pruned to the
    retention bounds.
    """
    settings = config.log
    live = _live_view(config)
    if settings.folder is None and live is None:
        return None
    path = None
    if settings.folder is not None:
        retention = Retention(
            None if settings.keep_total_mb is None else int(settings.keep_total_mb * 1e6),
            settings.keep_days,
        )
        reserve = RESERVE_BYTES if settings.max_size_mb is None else int(settings.max_size_mb * 1e6)
        try:
            prune(settings.folder, retention, reserve_bytes=reserve)
        except OSError as error:
            log.error("flight log retention skipped: %s", error)
        started = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        path = settings.folder / f"uav{config.mission.uav_id}_{started}.mcap"
        log.info("recording this flight to %s", path)
    max_bytes = None if settings.max_size_mb is None else int(settings.max_size_mb * 1e6)
    return FlightRecorder(
        path,
        clock_description=SERVICE_LOG_CLOCK,
        frame_rate_hz=settings.frame_rate_hz,
        frame_format="png" if settings.frame_rate_hz is None else "jpeg",
        max_bytes=max_bytes,
        live=live,
    )
