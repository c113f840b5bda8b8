"""``kind = "emulator-stream"``: the hil camera, received from the emulator's frame server.

The emulator renders what the UAV's camera would see and serves it on a
loopback TCP port (``emulator.camera_stream``; wire format in
``camera_wire``). This client may start before the server, and the server
may restart mid-run, so one receiver task owns the connection: it connects,
reads messages, and on any break reconnects with exponential backoff
(``reconnect_min_s`` doubling to ``reconnect_max_s``, reset once frames flow
again). ``read`` only ever waits for the receiver's newest frame, so a link
that is down shows as ``no_frames`` after the read's timeout, with the
link's state as the reason, and never as a hang.

Frames carry the emulator's capture time and frame counter from the header,
unchanged. JPEG decoding runs on the source's own thread. Only the newest
decoded frame is kept: a reader slower than the stream gets fresh images
and ``frames_dropped`` counts the ones it missed.
"""

from __future__ import annotations

import asyncio
import contextlib
import time

from companion.messages import CameraFrame
from companion.sensing.blocking_worker import BlockingWorker
from companion.sensing.camera_source import CameraConfig, CameraSource, CameraState, Clock
from companion.sensing.camera_wire import (
    LENGTH,
    CameraWireError,
    decode_frame,
    message_length,
    parse_message,
)

STALL_TIMEOUT_S = 5.0
"""Silence on an open connection after which it is presumed dead and replaced."""
_DECODE_TIMEOUT_S = 2.0
_CLOSE_TIMEOUT_S = 3.0


class EmulatorStreamSource(CameraSource):
    """A client of ``emulator.camera_stream.CameraStreamServer``; see the module docstring."""

    def __init__(self, config: CameraConfig, clock: Clock = time.monotonic) -> None:
        super().__init__(f"emulator stream {config.host}:{config.port}", clock)
        self.config = config
        self._worker = BlockingWorker(f"camera {self.name} decoder")
        self._receiver: asyncio.Task[None] | None = None
        self._link = "not connected yet"
        self._connections = 0

    @property
    def connections(self) -> int:
        """How many times a connection to the server was made (1 + reconnects)."""
        return self._connections

    async def _open_internal(self) -> None:
        self._worker.start()
        self._receiver = asyncio.create_task(
            self._receive_forever(), name=f"camera {self.name} receiver"
        )

    async def _read_internal(self, timeout_s: float) -> CameraFrame | None:
        return await self._read_newest(timeout_s)

    async def _close_internal(self) -> None:
        if self._receiver is not None:
            self._receiver.cancel()
            await asyncio.wait({self._receiver}, timeout=_CLOSE_TIMEOUT_S)
            self._receiver = None
        await self._worker.stop(_CLOSE_TIMEOUT_S)
        self._newest = None

    def _no_frame_reason(self, timeout_s: float) -> str:
        return f"no frame from {self.name} within {timeout_s:g} s: {self._link}"

    async def _receive_forever(self) -> None:
        cfg = self.config
        backoff_s = cfg.reconnect_min_s
        while True:
            problem, streamed = await self._connect_and_receive()
            if streamed:
                backoff_s = cfg.reconnect_min_s  # it worked for a while: retry promptly
            self._link = f"{problem}; reconnecting in {backoff_s:.3g} s"
            await asyncio.sleep(backoff_s)
            backoff_s = min(2.0 * backoff_s, cfg.reconnect_max_s)

    async def _connect_and_receive(self) -> tuple[str, bool]:
        """One connection's life: what ended it, and whether it delivered any frame."""
        cfg = self.config
        try:
            async with asyncio.timeout(cfg.open_timeout_s):
                reader, writer = await asyncio.open_connection(cfg.host, cfg.port)
        except (OSError, TimeoutError) as exc:
            return f"cannot connect ({exc or type(exc).__name__})", False
        self._connections += 1
        self._link = "connected, waiting for the first frame"
        streamed = False
        try:
            while True:
                async with asyncio.timeout(STALL_TIMEOUT_S):
                    prefix = await reader.readexactly(LENGTH.size)
                    body = await reader.readexactly(message_length(prefix))
                header, payload = parse_message(body)
                frame = await self._worker.run(
                    decode_frame, header, payload, timeout_s=_DECODE_TIMEOUT_S
                )
                streamed = True
                self._link = "streaming"
                self._offer_newest(frame)
        except asyncio.IncompleteReadError:
            return "the server closed the connection", streamed
        except TimeoutError:
            return f"no data for {STALL_TIMEOUT_S:g} s (or a decode overran)", streamed
        except OSError as exc:
            return f"connection lost ({exc})", streamed
        except CameraWireError as exc:
            self._set_state(CameraState.FAILED, f"{self.name}: {exc}")
            return f"refused the stream ({exc})", streamed
        finally:
            writer.close()
            with contextlib.suppress(OSError, TimeoutError):
                async with asyncio.timeout(1.0):
                    await writer.wait_closed()
