"""``companion run`` and ``companion check-config``: the service's process edge.

Here and only here the service touches the outside: it reads the config,
opens MAVSDK, the rover radio and the camera, installs the SIGTERM/SIGINT
handlers, and routes MAVSDK's own log lines into ``logging`` (one line per
event, no colours on systemd's journal). Exit status: 0 mission complete or
stopped on request, 1 a safe action ended the flight or a link could not be
opened, 2 the config does not validate.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import sys
from pathlib import Path

from companion.offboard.mavsdk_link import MavsdkVehicleLink
from companion.rover_client import RoverLinkClient
from companion.sensing.camera_source import CameraOpenError, CameraSource, open_camera
from companion.service.config import ConfigError, ServiceConfig, load_service_config
from companion.service.flight_service import (
    EXIT_FAILED,
    FlightService,
    service_clock,
    write_stats,
)
from rover_link.transports.base import Transport, TransportError, transport_class

EXIT_BAD_CONFIG = 2
log = logging.getLogger("companion.service")
_mavsdk_log = logging.getLogger("mavsdk")


def _route_mavsdk_logs() -> None:
    """MAVSDK's native log → ``logging`` (its INFO/DEBUG chatter at DEBUG)."""
    import mavsdk
    from mavsdk.logging import LogLevel

    levels = {
        LogLevel.DEBUG: logging.DEBUG,
        LogLevel.INFO: logging.DEBUG,
        LogLevel.WARN: logging.WARNING,
        LogLevel.ERROR: logging.ERROR,
    }

    def forward(level: LogLevel, message: str, file: str | None, line: int) -> bool:
        _mavsdk_log.log(levels.get(level, logging.INFO), "%s", message)
        return True

    mavsdk.log_subscribe(forward)


def check_config(path: str) -> int:
    try:
        load_service_config(path)
    except ConfigError as exc:
        for line in exc.errors:
            print(line, file=sys.stderr)
        return EXIT_BAD_CONFIG
    print(f"{path}: ok")
    return 0


async def serve(config: ServiceConfig, stats_out: str | None = None) -> int:
    """Open the edges, fly, close every edge again (each with a bounded wait)."""
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(signum, stop.set)
    clock = service_clock()
    epoch_s: float = clock.epoch_s  # type: ignore[attr-defined]

    vehicle = MavsdkVehicleLink(
        config.vehicle.connection_url, expected_system_id=config.vehicle.system_id, clock=clock
    )
    transport: Transport | None = None
    camera: CameraSource | None = None
    try:
        try:
            transport = await transport_class(config.rover_link.transport).open(
                config.rover_link.settings
            )
        except (TransportError, OSError) as exc:
            log.error("rover link cannot be opened: %s", exc)
            return EXIT_FAILED
        client = RoverLinkClient(
            transport, config.mission.uav_id, config.rover_link.max_age_s, clock=clock
        )
        if config.camera is not None:
            camera = open_camera(config.camera, clock=clock)
            try:
                await camera.open()
            except CameraOpenError as exc:
                log.error("camera cannot be opened: %s", exc)
                return EXIT_FAILED
        # The emulator stamps its frames on CLOCK_MONOTONIC itself; other sources use ours.
        offset = (
            epoch_s
            if config.camera is not None and config.camera.kind == "emulator-stream"
            else 0.0
        )
        service = FlightService(
            config, vehicle, client, camera, clock=clock, frame_time_offset_s=offset
        )
        status = await service.run(stop)
        if stats_out:
            write_stats(service, stats_out)
        return status
    finally:
        await vehicle.close()
        if camera is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(camera.close(), 5.0)
        if transport is not None:
            await transport.close()
        for signum in (signal.SIGTERM, signal.SIGINT):
            loop.remove_signal_handler(signum)


def run(path: str, stats_out: str | None = None, log_level: str = "INFO") -> int:
    logging.basicConfig(
        level=log_level, stream=sys.stderr, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    try:
        config = load_service_config(path)
    except ConfigError as exc:
        for line in exc.errors:
            print(line, file=sys.stderr)
        return EXIT_BAD_CONFIG
    _route_mavsdk_logs()
    if stats_out:
        Path(stats_out).parent.mkdir(parents=True, exist_ok=True)
    return asyncio.run(serve(config, stats_out))
