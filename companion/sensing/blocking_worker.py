"""One named thread, owned by one camera source or server, for OpenCV's blocking calls.

Why not the loop's default executor: its threads outlive the object that used
them (they are joined only when the loop shuts down), so a closed camera
could not prove it left nothing behind, and a call stuck on a dead device
would hold a slot other sources need. Here each owner starts its thread,
submits calls in order (one at a time, so an OpenCV object is only ever
touched from one thread), and ``stop`` waits for the thread with a timeout.
A call that overruns its caller's timeout keeps running alone; its result
is dropped.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import queue
import threading
from collections.abc import Callable
from typing import Any, TypeVar

_T = TypeVar("_T")
_log = logging.getLogger(__name__)

_Call = tuple[Callable[..., Any], tuple[Any, ...], concurrent.futures.Future[Any]]


class BlockingWorker:
    """Runs submitted callables one after another on its own daemon thread."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._calls: queue.SimpleQueue[_Call | None] = queue.SimpleQueue()
        self._exited: concurrent.futures.Future[None] = concurrent.futures.Future()
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def start(self) -> None:
        self._thread.start()

    def submit(self, fn: Callable[..., _T], *args: Any) -> asyncio.Future[_T]:
        """Queue ``fn(*args)``; the returned future (on the running loop) gets its result."""
        if self._stopping.is_set() or not self._thread.is_alive():
            raise RuntimeError(f"worker {self.name} is not running")
        future: concurrent.futures.Future[_T] = concurrent.futures.Future()
        self._calls.put((fn, args, future))
        return asyncio.wrap_future(future)

    async def run(self, fn: Callable[..., _T], *args: Any, timeout_s: float) -> _T:
        """``fn(*args)`` on the worker thread; ``TimeoutError`` if it takes longer than that."""
        # asyncio.timeout, not wait_for: on 3.11 wait_for can swallow a cancellation
        # (see rover_link.transports.base), and camera loops must stop when told.
        async with asyncio.timeout(timeout_s):
            return await self.submit(fn, *args)

    async def stop(self, timeout_s: float) -> bool:
        """Let the current call finish, skip queued ones, end the thread; True if it ended."""
        self._stopping.set()
        if self._thread.ident is None:
            return True  # never started
        self._calls.put(None)
        try:
            await asyncio.wait_for(asyncio.shield(asyncio.wrap_future(self._exited)), timeout_s)
        except TimeoutError:
            _log.warning("worker thread %s still busy %.1f s after stop", self.name, timeout_s)
            return False
        self._thread.join(timeout=timeout_s)
        return not self._thread.is_alive()

    def _run(self) -> None:
        try:
            while True:
                call = self._calls.get()
                if call is None:
                    return
                fn, args, future = call
                if self._stopping.is_set():
                    future.cancel()
                    continue
                if not future.set_running_or_notify_cancel():
                    continue
                try:
                    result = fn(*args)
                except BaseException as exc:
                    future.set_exception(exc)
                else:
                    future.set_result(result)
        finally:
            self._exited.set_result(None)


def post_to_loop(
    loop: asyncio.AbstractEventLoop | None, fn: Callable[..., Any], *args: Any
) -> bool:
    """From a worker thread, have ``fn(*args)`` run on ``loop``; False once the loop has closed.

    A closed loop means nobody reads any more: the caller's thread should stop.
    """
    if loop is None:
        return True
    try:
        loop.call_soon_threadsafe(fn, *args)
    except RuntimeError:
        return False
    return True
