"""The live view: the flight log's channels served over Foxglove's WebSocket protocol, live.

Why a sink and not a new path: the recorder already turns every cycle into
channels (typed JSON + Foxglove's well-known protobuf); the live view is a
second ``LogSink`` beside the MCAP file, so Foxglove shows live exactly what
a log will hold (``FlightRecorder(path, live=LiveView(...))``, or
``FlightRecorder(None, live=...)`` to serve without recording).

The server is the Foxglove SDK's (``foxglove-sdk``, ``pip install
coopland[live]``), in a context of its own so several views in one process
stay apart. It binds to 127.0.0.1 unless told otherwise: a live view on the
vehicle's Wi-Fi is a deliberate choice (``[live] host``), never a default.
Messages to a client that cannot keep up are dropped by the server (its
backlog is bounded), never queued in the flight's memory; the recorder's
thread only hands bytes over.
"""

from __future__ import annotations

import logging
from typing import Any

from companion.flight_log.topics import Channel
from companion.flight_log.wire_schema import WireSchema

logger = logging.getLogger(__name__)

LOOPBACK = "127.0.0.1"
DEFAULT_PORT = 8765  # Foxglove's default for a WebSocket connection


class LiveViewError(RuntimeError):
    """The live view cannot start (the SDK is missing, the port is taken)."""


class LiveView:
    """A Foxglove WebSocket server fed by the recorder (a ``LogSink``)."""

    def __init__(
        self, host: str = LOOPBACK, port: int = DEFAULT_PORT, *, name: str = "coopland"
    ) -> None:
        try:
            import foxglove
        except ModuleNotFoundError as error:
            raise LiveViewError(
                "the live view needs the Foxglove SDK: pip install 'coopland[live]'"
            ) from error
        self._foxglove = foxglove
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(
                name=name, host=host, port=port, context=self._context
            )
        except Exception as error:  # the SDK raises its own error type for a taken port
            raise LiveViewError(f"cannot serve the live view on {host}:{port}: {error}") from error
        self.host = host
        self._channels: dict[str, Any] = {}
        self._closed = False
        logger.info("live view: Foxglove WebSocket on ws://%s:%d", host, self.port)

    @property
    def port(self) -> int:
        return int(self._server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    @property
    def recording(self) -> bool:
        return not self._closed

    def write(
        self, channel: Channel, schema: WireSchema, payload: bytes, log_time_ns: int, sequence: int
    ) -> None:
        if self._closed:
            return
        live = self._channels.get(channel.topic)
        if live is None:
            fg = self._foxglove
            live = self._channels[channel.topic] = fg.Channel(
                channel.topic,
                schema=fg.Schema(name=schema.name, encoding=schema.encoding, data=schema.data),
                message_encoding=schema.message_encoding,
                context=self._context,
                metadata=channel.metadata,
            )
        live.log(payload, log_time=max(0, log_time_ns))

    def boundary(self) -> bool:
        return False  # nothing to flush: every message is already on its way

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._server.stop()


def parse_address(text: str, default_host: str = LOOPBACK) -> tuple[str, int]:
    """``PORT`` or ``HOST:PORT`` (``--live``); port 0 lets the system choose one."""
    host, _, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not 0 <= number <= 65535:
        raise ValueError(f"expected PORT or HOST:PORT, got {text!r}")
    return host or default_host, number
