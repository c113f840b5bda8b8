"""The hil camera: serves the emulator's rendered frames to companions over loopback TCP.

In hil mode each companion runs as it would on the vehicle and reads its
camera through the ``emulator-stream`` backend; this is the other end. The
render loop calls ``publish(frame)`` for every frame it draws; the server
JPEG-encodes it once on its own thread (so the render loop never waits for
the encoder) and offers the message to every connected client. Wire format:
``companion.sensing.camera_wire``.

Memory stays flat whatever the clients do: each client holds at most one
unsent message, replaced by a newer frame when the client is still busy with
the previous one (counted in ``frames_dropped``), and a message is written
only after the socket has drained the previous one. A frame published while
the encoder is still busy replaces the one waiting for it. A client that
accepts nothing for ``stall_timeout_s`` is disconnected; its companion
reconnects.

Loopback only: the stream has no authentication, and hil runs on one
machine.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import logging
from types import TracebackType
from typing import Self

import numpy as np

from companion.messages import CameraFrame
from companion.sensing.blocking_worker import BlockingWorker
from companion.sensing.camera_wire import encode_frame_message

_log = logging.getLogger(__name__)

_IDLE_CHECK_S = 1.0
"""How often an idle client's task checks whether the client has gone."""
_START_TIMEOUT_S = 5.0


class _Client:
    """One connected companion: its newest unsent message and the task that sends it."""

    def __init__(self, writer: asyncio.StreamWriter, task: asyncio.Task[None] | None) -> None:
        self.writer = writer
        self.task = task
        self.pending: bytes | None = None
        self.wake = asyncio.Event()
        self.sent = 0

    @property
    def buffered_bytes(self) -> int:
        pending = len(self.pending) if self.pending is not None else 0
        return pending + self.writer.transport.get_write_buffer_size()


class CameraStreamServer:
    """Loopback TCP server of camera frames: ``start``, ``publish`` each frame, ``stop``."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        jpeg_quality: int = 90,
        stall_timeout_s: float = 5.0,
    ) -> None:
        if not _is_loopback(host):
            raise ValueError(f"camera stream serves loopback only, got host {host!r}")
        if not 1 <= jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100, got {jpeg_quality}")
        if not stall_timeout_s > 0:
            raise ValueError(f"stall_timeout_s must be > 0, got {stall_timeout_s}")
        self.host = host
        self.jpeg_quality = jpeg_quality
        self.stall_timeout_s = stall_timeout_s
        self._requested_port = port
        self._server: asyncio.Server | None = None
        self._worker = BlockingWorker(f"camera stream {host}:{port} encoder")
        self._clients: set[_Client] = set()
        self._encoding: asyncio.Future[bytes] | None = None
        self._next: CameraFrame | None = None
        self._running = False
        self.frames_published = 0
        self.frames_encoded = 0
        self.frames_sent = 0
        self.frames_dropped = 0  # skipped before encoding, or replaced while a client was busy

    @property
    def port(self) -> int:
        """The bound port (the one the OS picked when constructed with ``port=0``)."""
        if self._server is None or not self._server.sockets:
            raise RuntimeError("camera stream server is not started")
        port: int = self._server.sockets[0].getsockname()[1]
        return port

    @property
    def client_count(self) -> int:
        return len(self._clients)

    @property
    def buffered_bytes(self) -> int:
        """Bytes held for clients right now: unsent messages plus socket write buffers."""
        return sum(c.buffered_bytes for c in self._clients)

    async def start(self) -> None:
        if self._server is not None:
            raise RuntimeError("camera stream server started twice")
        self._worker.start()
        async with asyncio.timeout(_START_TIMEOUT_S):
            self._server = await asyncio.start_server(
                self._serve_client, self.host, self._requested_port
            )
        self._running = True
        _log.info("camera stream serving on %s:%d", self.host, self.port)

    def publish(self, frame: CameraFrame) -> None:
        """Offer ``frame`` to every client; returns at once (encoding happens off the loop).

        Call it from the event loop's thread. Frames carry their capture time
        and seq to the client unchanged; the image is copied, so the caller may
        reuse its buffer.
        """
        if not self._running:
            raise RuntimeError("publish() on a camera stream server that is not running")
        image = frame.image_bgr
        if not (isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.ndim in (2, 3)):
            raise ValueError("frame.image_bgr must be a uint8 image (H×W or H×W×3)")
        if frame.seq < 0:
            raise ValueError(f"frame.seq must be >= 0, got {frame.seq}")
        self.frames_published += 1
        if not self._clients:
            return  # nobody to send to: do not spend a core encoding
        # The encoder reads the image later, on its thread; a caller reusing its
        # buffer for the next render must not tear this frame (a copy is ~0.1 ms).
        frame = CameraFrame(t_s=frame.t_s, image_bgr=image.copy(), seq=frame.seq)
        if self._encoding is not None:
            if self._next is not None:
                self.frames_dropped += 1
            self._next = frame
            return
        self._encode(frame)

    async def stop(self, timeout_s: float = 3.0) -> None:
        """Disconnect every client, close the socket and the encoder; safe to call twice."""
        if self._server is None or not self._running:
            await self._worker.stop(timeout_s)
            return
        self._running = False
        self._server.close()
        # End client tasks by cutting their sockets, not by cancelling them: Python
        # 3.11's start_server reports a cancelled handler task as an unhandled error.
        tasks = [c.task for c in self._clients if c.task is not None]
        for client in self._clients:
            client.wake.set()
            client.writer.transport.abort()
        if tasks:
            _, stuck = await asyncio.wait(tasks, timeout=timeout_s)
            for task in stuck:
                task.cancel()
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(timeout_s):
                await self._server.wait_closed()
        if self._encoding is not None:
            self._encoding.cancel()
            self._encoding = None
        self._next = None
        await self._worker.stop(timeout_s)

    async def __aenter__(self) -> Self:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.stop()

    def _encode(self, frame: CameraFrame) -> None:
        self._encoding = self._worker.submit(encode_frame_message, frame, self.jpeg_quality)
        self._encoding.add_done_callback(self._encoded)

    def _encoded(self, future: asyncio.Future[bytes]) -> None:
        self._encoding = None
        if future.cancelled() or not self._running:
            return
        exc = future.exception()
        if exc is not None:
            _log.error("camera stream: could not encode a frame: %s", exc)
        else:
            self.frames_encoded += 1
            message = future.result()
            for client in self._clients:
                if client.pending is not None:
                    self.frames_dropped += 1
                client.pending = message
                client.wake.set()
        if self._next is not None:
            frame, self._next = self._next, None
            self._encode(frame)

    async def _serve_client(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        client = _Client(writer, asyncio.current_task())
        self._clients.add(client)
        peer = writer.get_extra_info("peername")
        _log.info("camera stream: client %s connected", peer)
        try:
            while self._running and not reader.at_eof():
                if client.pending is None:
                    client.wake.clear()
                    with contextlib.suppress(TimeoutError):
                        async with asyncio.timeout(_IDLE_CHECK_S):
                            await client.wake.wait()
                    continue
                message, client.pending = client.pending, None
                writer.write(message)
                async with asyncio.timeout(self.stall_timeout_s):
                    await writer.drain()
                client.sent += 1
                self.frames_sent += 1
        except TimeoutError:
            _log.warning("camera stream: client %s stalled; disconnecting it", peer)
        except OSError as exc:
            _log.info("camera stream: client %s gone (%s)", peer, exc)
        finally:
            self._clients.discard(client)
            writer.close()
            with contextlib.suppress(OSError, TimeoutError):
                async with asyncio.timeout(1.0):
                    await writer.wait_closed()


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
