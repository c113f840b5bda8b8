"""The rover operator's local control socket: ``rover-link engage`` / ``disengage`` (issue 12.1).

The fleet engage is the operator's word, so it must come from the rover's own
console, never from the radio: a unix stream socket in the daemon's runtime
directory (``/run/coopland-rover/control.sock``), mode 0660 in a 0750
directory, owner and group ``coopland`` — only root and members of the
coopland group can reach it; nothing on the network can.

One request per connection, one JSON line each way, both bounded (1 KiB, 2 s),
so a stuck or hostile client costs the daemon nothing::

    -> {"command": "engage", "uav_ids": [1, 2]}
    <- {"ok": true, "engaged": [1, 2]}
    <- {"ok": false, "error": "UAV ids [7] are not in [queue] uav_ids [1, 2]"}

``command`` is ``engage``, ``disengage`` or ``status`` (no ids).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import socket
import stat
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

MAX_REQUEST_BYTES = 1024
REQUEST_TIMEOUT_S = 2.0
SOCKET_MODE = 0o660
COMMANDS = ("engage", "disengage", "status")

Handler = Callable[[str, tuple[int, ...]], tuple[int, ...]]
"""(command, uav ids) -> the engaged ids after it; ValueError for a refused request."""


class ControlError(Exception):
    """The daemon could not be reached, or refused the request (the message says which)."""


def parse_request(line: bytes) -> tuple[str, tuple[int, ...]]:
    """The command and ids of one request line; ValueError (one line) for anything else."""
    try:
        data = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError):
        raise ValueError("not a JSON request") from None
    if not isinstance(data, dict) or data.get("command") not in COMMANDS:
        raise ValueError(f"expected {{'command': one of {', '.join(COMMANDS)}, 'uav_ids': [...]}}")
    ids = data.get("uav_ids", [])
    if not isinstance(ids, list) or not all(
        isinstance(i, int) and not isinstance(i, bool) and 1 <= i <= 0xFF for i in ids
    ):
        raise ValueError("'uav_ids' must be a list of UAV ids in 1..255")
    return data["command"], tuple(ids)


class ControlServer:
    """Serves the socket at ``path`` until ``close()``; requests go to ``handler``."""

    def __init__(self, path: Path, handler: Handler) -> None:
        self.path = path
        self.handler = handler
        self._server: asyncio.Server | None = None

    async def start(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            if stat.S_ISSOCK(os.lstat(self.path).st_mode):
                os.unlink(self.path)  # left by a daemon that was killed
        self._server = await asyncio.start_unix_server(
            self._serve, path=str(self.path), limit=MAX_REQUEST_BYTES
        )
        os.chmod(self.path, SOCKET_MODE)

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        reply: dict[str, Any]
        try:
            async with asyncio.timeout(REQUEST_TIMEOUT_S):
                line = await reader.readline()
            command, ids = parse_request(line)
            reply = {"ok": True, "engaged": list(self.handler(command, ids))}
        except (TimeoutError, ValueError, asyncio.LimitOverrunError, ConnectionError) as exc:
            reply = {"ok": False, "error": str(exc) or type(exc).__name__}
        try:
            writer.write((json.dumps(reply) + "\n").encode())
            async with asyncio.timeout(REQUEST_TIMEOUT_S):
                await writer.drain()
        except (TimeoutError, ConnectionError):
            pass
        finally:
            writer.close()
            with contextlib.suppress(ConnectionError, TimeoutError):
                async with asyncio.timeout(REQUEST_TIMEOUT_S):
                    await writer.wait_closed()

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(REQUEST_TIMEOUT_S):
                    await self._server.wait_closed()
            self._server = None
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)


def send_request(path: Path, command: str, uav_ids: Sequence[int]) -> tuple[int, ...]:
    """Ask the running daemon; the engaged ids after the request, or ControlError."""
    request = json.dumps({"command": command, "uav_ids": list(uav_ids)}) + "\n"
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
            sock.settimeout(REQUEST_TIMEOUT_S)
            sock.connect(str(path))
            sock.sendall(request.encode())
            answer = sock.makefile("rb").readline(MAX_REQUEST_BYTES)
    except FileNotFoundError:
        raise ControlError(f"{path}: no such socket (is the rover daemon running?)") from None
    except PermissionError:
        raise ControlError(f"{path}: permission denied (root or the coopland group)") from None
    except OSError as exc:
        raise ControlError(f"{path}: {exc.strerror or exc}") from None
    try:
        reply = json.loads(answer)
        if reply.get("ok") is True:
            return tuple(int(i) for i in reply["engaged"])
        message = str(reply.get("error", "refused"))
    except (json.JSONDecodeError, AttributeError, KeyError, TypeError, ValueError):
        message = "the daemon's answer was not understood"
    raise ControlError(f"{path}: {message}")
