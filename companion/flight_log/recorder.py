"""The flight recorder: every control cycle's typed messages, to an MCAP file Foxglove opens.

Why it records exactly the pipeline's inputs and outputs (STYLE.md, PX4's
ulog): the pipeline is deterministic given its inputs, so a log of
(telemetry, flag, frame, rover state) per cycle is enough to replay it, and
the outputs beside them (detection, estimate, command, setpoint,
transitions) are what replay is checked against and what a person plots.

One clock: every message of a cycle gets the same log time (and publish
time), taken from ``clock()`` when one is given (``time.monotonic`` in a
real run) or else from the cycle's telemetry stamp (the simulated clock in
fast mode). The file's metadata states which, in the caller's words
(``clock_description``). The messages keep their own stamps (``t_s``) in
their payload, bit for bit.

Each cycle's messages share the MCAP ``sequence`` number (the UAV's cycle
count), which is how replay regroups them; a cycle reaches the disk whole
or not at all (see ``segment_writer``).

The recorder never raises into the flight: a full disk or a bug in here
logs one error and recording stops, the flight goes on.
"""

from __future__ import annotations

import functools
import logging
import math
import threading
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, Concatenate, ParamSpec, Protocol, TypeVar

from companion.flight_log import message_codec
from companion.flight_log.config_record import ConfigRecord
from companion.flight_log.foxglove_view import (
    FoxgloveOut,
    FoxgloveView,
    MapOrigin,
    camera_frame,
    log_line,
)
from companion.flight_log.frame_codec import (
    FOXGLOVE_SCHEMA_NAME,
    FRAME_FORMATS,
    compressed_image_schema,
    encode_frame,
)
from companion.flight_log.log_line_handler import LogLineHandler
from companion.flight_log.segment_writer import SegmentWriter
from companion.flight_log.topics import (
    AUTOPILOT_TIME,
    CONFIG,
    ROVER_TRUTH_CHANNEL,
    TRUTH_UAV,
    Channel,
    uav_channel,
)
from companion.flight_log.wire_schema import WireSchema, json_wire_schema, typed_message_schema
from companion.messages import AutopilotTime, CameraFrame, RoverState, VehicleTelemetry
from companion.pipeline import CycleInputs, CycleOutputs, PipelineConfig

logger = logging.getLogger(__name__)

FORMAT_VERSION = "2"  # 2: Foxglove's well-known schemas (protobuf) beside the typed channels
_FRAME_SCHEMA = json_wire_schema(FOXGLOVE_SCHEMA_NAME, compressed_image_schema())
P = ParamSpec("P")
R = TypeVar("R")


class LogSink(Protocol):
    """Where the recorder's messages go: the MCAP file (``SegmentWriter``), the live view…

    ``boundary()`` ends a group of messages (a cycle) and returns True when
    the sink began a new self-describing unit (a new file segment) that needs
    the configs again.
    """

    @property
    def recording(self) -> bool: ...

    def write(
        self, channel: Channel, schema: WireSchema, payload: bytes, log_time_ns: int, sequence: int
    ) -> None: ...

    def boundary(self) -> bool: ...

    def close(self) -> None: ...


def _never_raises(
    method: Callable[Concatenate[FlightRecorder, P], None],
) -> Callable[Concatenate[FlightRecorder, P], None]:
    """Turn any failure inside the recorder into one logged error and a recorder that is off."""

    @functools.wraps(method)
    def guarded(self: FlightRecorder, *args: P.args, **kwargs: P.kwargs) -> None:
        with self._lock:  # the pipeline's thread records cycles, the service's logs lines
            if not self.recording:
                return
            try:
                method(self, *args, **kwargs)
            except Exception:
                self._broken = True
                logger.exception(
                    "flight log disabled after an internal error; the flight continues"
                )

    return guarded


class FlightRecorder:
    def __init__(
        self,
        path: str | Path | None,
        *,
        clock_description: str,
        clock: Callable[[], float] | None = None,
        frame_rate_hz: float | None = 5.0,
        frame_format: str = "jpeg",
        max_bytes: int | None = None,
        chunk_size: int = 64 * 1024,
        flush_interval_s: float = 0.2,
        fsync_interval_s: float | None = 1.0,
        live: LogSink | None = None,
        geodetic_origin: MapOrigin | None = None,
    ) -> None:
        """Start a log at ``path`` (or ``path``'s ``_000``, ``_001`` … segments with ``max_bytes``).

        ``frame_rate_hz``: camera frames kept per second (None: every frame,
        0: none); ``frame_format``: "jpeg" to look at, "png" (lossless) to
        replay vision from. ``chunk_size``, ``flush_interval_s`` and
        ``fsync_interval_s`` bound what a crash loses (``segment_writer``).
        ``live``: a second sink that gets every message too (the Foxglove
        WebSocket view, ``live_view``); ``path`` None records to it alone.
        ``geodetic_origin``: where the world frame's origin is on the earth, for
        the Map panel (no ``LocationFix`` without it).
        """
        if frame_format not in FRAME_FORMATS:
            raise ValueError(f"frame_format must be one of {FRAME_FORMATS}, got {frame_format!r}")
        if max_bytes is not None and max_bytes <= 0:
            raise ValueError(f"max_bytes must be > 0 (or None), got {max_bytes}")
        self.clock_description = clock_description
        self._clock = clock
        self._frame_period_s = (
            None
            if frame_rate_hz is None
            else (math.inf if frame_rate_hz <= 0 else 1 / frame_rate_hz)
        )
        self._frame_format = frame_format
        self._configs: dict[int, ConfigRecord] = {}
        self._cycles: dict[int, int] = {}
        self._last_frame_t_s: dict[int, float] = {}
        self._truth_seq = 0
        self._time_seq = 0
        self._log_time_ns = 0
        self._broken = False
        self._lock = threading.RLock()
        self._view = FoxgloveView(geodetic_origin)
        self._log_lines: tuple[logging.Logger, LogLineHandler] | None = None
        metadata = {
            "clock": clock_description,
            "log_time_source": "recorder clock()" if clock else "telemetry.t_s of each cycle",
            "time_unit": "ns",
            "format_version": FORMAT_VERSION,
            # Replay reads these two to know whether the frames are every one the
            # pipeline consumed, pixel for pixel ("all" + "png"), or only a look.
            "frame_rate_hz": "all" if frame_rate_hz is None else repr(float(frame_rate_hz)),
            "frame_format": frame_format,
            "flush_interval_s": repr(flush_interval_s),
            "fsync_interval_s": repr(fsync_interval_s),
        }
        self._writer = (
            None
            if path is None
            else SegmentWriter(
                path,
                metadata=metadata,
                chunk_size=chunk_size,
                max_bytes=max_bytes,
                flush_interval_s=flush_interval_s,
                fsync_interval_s=fsync_interval_s,
            )
        )
        self._sinks: list[LogSink] = [s for s in (self._writer, live) if s is not None]

    @property
    def recording(self) -> bool:
        """False once the log was closed, or given up after a disk or internal error."""
        return any(s.recording for s in self._sinks) and not self._broken

    @property
    def paths(self) -> list[Path]:
        """The files written so far, in order (one, unless the log rotated)."""
        return [] if self._writer is None else list(self._writer.paths)

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def _stamp(self, t_s: float) -> int:
        """The log time in ns on the one clock, never going back, so file order is time order."""
        t = self._clock() if self._clock is not None else t_s
        ns = round(t * 1e9) if math.isfinite(t) else 0
        self._log_time_ns = max(self._log_time_ns, ns)
        return self._log_time_ns

    def _emit(
        self, channel: Channel, schema: WireSchema, payload: bytes, t_ns: int, seq: int
    ) -> None:
        for sink in self._sinks:
            sink.write(channel, schema, payload, t_ns, seq)

    def _write(self, channel: Channel, message: Any, log_time_ns: int, sequence: int) -> None:
        payload = message_codec.encode(message)
        self._emit(channel, typed_message_schema(type(message)), payload, log_time_ns, sequence)

    def _write_foxglove(self, items: Iterable[FoxgloveOut], t_ns: int, seq: int) -> None:
        for channel, schema, payload in items:
            self._emit(channel, schema, payload, t_ns, seq)

    def _write_config(self, record: ConfigRecord, sinks: Iterable[LogSink]) -> None:
        channel = uav_channel(record.uav_id, CONFIG)
        payload = message_codec.encode(record)
        for sink in sinks:
            sink.write(channel, typed_message_schema(ConfigRecord), payload, self._log_time_ns, 0)

    def _boundary(self) -> None:
        for sink in self._sinks:
            if sink.boundary():  # a new segment: make it self-describing too
                for record in self._configs.values():
                    self._write_config(record, [sink])
                self._view.reset_static()
                sink.boundary()

    @_never_raises
    def record_config(
        self, uav_id: int, config: PipelineConfig, *, estimator: str, engagement: int = 1
    ) -> None:
        """How this UAV's pipeline is built (``estimator``: its estimator's ``source``)."""
        record = ConfigRecord(
            uav_id=uav_id, estimator=estimator, pipeline=config, engagement=engagement
        )
        self._configs[uav_id] = record
        if self._clock is not None:
            self._stamp(0.0)
        self._write_config(record, self._sinks)
        for sink in self._sinks:
            sink.boundary()

    def _frame_due(self, uav_id: int, frame: CameraFrame) -> bool:
        if self._frame_period_s is None:
            return True
        last = self._last_frame_t_s.get(uav_id)
        return last is None or frame.t_s - last >= self._frame_period_s - 1e-9

    @_never_raises
    def record_cycle(self, uav_id: int, inputs: CycleInputs, outputs: CycleOutputs) -> None:
        """One ``pipeline.step``: what went in and what came out, in one chunk-atomic group."""
        t_ns = self._stamp(inputs.telemetry.t_s)
        seq = self._cycles.get(uav_id, 0)
        self._cycles[uav_id] = seq + 1
        write = self._write
        write(uav_channel(uav_id, "telemetry"), inputs.telemetry, t_ns, seq)
        if inputs.flag is not None:
            write(uav_channel(uav_id, "flag"), inputs.flag, t_ns, seq)
        if inputs.rover is not None:
            write(uav_channel(uav_id, "rover_state"), inputs.rover, t_ns, seq)
        frame_logged = inputs.frame is not None and self._frame_due(uav_id, inputs.frame)
        if frame_logged:
            assert inputs.frame is not None
            self._last_frame_t_s[uav_id] = inputs.frame.t_s
            payload = encode_frame(inputs.frame, camera_frame(uav_id), self._frame_format)
            self._emit(uav_channel(uav_id, "frame"), _FRAME_SCHEMA, payload, t_ns, seq)
        if outputs.detection is not None:
            write(uav_channel(uav_id, "detection"), outputs.detection, t_ns, seq)
        if outputs.estimate is not None:
            write(uav_channel(uav_id, "estimate"), outputs.estimate, t_ns, seq)
        if outputs.command is not None:
            write(uav_channel(uav_id, "command"), outputs.command, t_ns, seq)
        if outputs.setpoint is not None:
            write(uav_channel(uav_id, "setpoint"), outputs.setpoint, t_ns, seq)
        for transition in outputs.transitions:
            write(uav_channel(uav_id, "mode_transition"), transition, t_ns, seq)
        view = self._view.cycle(t_ns, self._configs.get(uav_id), inputs, outputs, frame_logged)
        self._write_foxglove(view, t_ns, seq)
        self._boundary()

    @_never_raises
    def record_truth(
        self,
        t_s: float,
        *,
        rover: RoverState | None = None,
        uavs: Mapping[int, VehicleTelemetry] | None = None,
    ) -> None:
        """Ground truth (emulator only): the rover and each airframe as they really are."""
        t_ns = self._stamp(t_s)
        seq = self._truth_seq
        self._truth_seq += 1
        if rover is not None:
            self._write(ROVER_TRUTH_CHANNEL, rover, t_ns, seq)
        for uav_id, state in (uavs or {}).items():
            self._write(uav_channel(uav_id, TRUTH_UAV), state, t_ns, seq)
        unflown = {k: v for k, v in (uavs or {}).items() if k not in self._configs}
        self._write_foxglove(self._view.truth(t_ns, rover, unflown), t_ns, seq)
        self._boundary()

    def set_geodetic_origin(self, origin: MapOrigin) -> None:
        """The world frame's origin on the earth, once the autopilot says: map fixes from now."""
        with self._lock:
            self._view.geodetic_origin = origin

    @_never_raises
    def record_autopilot_time(self, uav_id: int, reading: AutopilotTime) -> None:
        """A reading of PX4's clocks (``/uavN/autopilot_time``): lines the log up with the .ulg."""
        t_ns = self._stamp(reading.t_s)
        seq = self._time_seq
        self._time_seq += 1
        self._write(uav_channel(uav_id, AUTOPILOT_TIME), reading, t_ns, seq)

    @_never_raises
    def record_log_line(self, record: logging.LogRecord, t_s: float) -> None:
        """One of the service's log lines, as ``foxglove.Log`` on ``/log`` (at ``t_s``, log clock).

        It joins the chunk being filled and reaches the disk with the next cycle.
        """
        t_ns = self._stamp(t_s)
        self._write_foxglove([log_line(t_ns, record)], t_ns, 0)

    def capture_log_lines(self, clock: Callable[[], float], logger_name: str = "") -> None:
        """Record every INFO-or-worse line of ``logger_name`` (default: all) until ``close()``.

        ``clock`` gives the log clock's time (the service's clock).
        """
        handler = LogLineHandler(self, clock)
        target = logging.getLogger(logger_name)
        target.addHandler(handler)
        self._log_lines = (target, handler)

    def close(self) -> None:
        """Finish the file (summary, indexes, fsync); the flight never sees an error from here."""
        if self._log_lines is not None:
            target, handler = self._log_lines
            target.removeHandler(handler)
            self._log_lines = None
        with self._lock:
            for sink in self._sinks:
                try:
                    sink.close()
                except Exception:
                    logger.exception("flight log: closing failed; the data already flushed is kept")
