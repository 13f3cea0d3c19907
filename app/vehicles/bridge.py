"""A bounded queue from any thread (MAVSDK's callback threads) to one asyncio consumer.

MAVSDK calls back on its own threads and queues callbacks without bound, so a callback
must return at once and never wait on the event loop. :class:`ThreadBridge` gives them
a non-blocking ``put`` that drops the *oldest* item when full (the estimator wants the
newest telemetry, and a backlog would only add latency) and counts what it dropped.
The loop is woken once per empty-to-non-empty transition, not once per item, so a
burst of samples costs one ``call_soon_threadsafe``.
"""

from __future__ import annotations

import asyncio
import threading
from collections import deque
from typing import Generic, TypeVar

T = TypeVar("T")


class ThreadBridge(Generic[T]):
    """Bounded, drop-oldest hand-over from producer threads to an asyncio task.

    Parameters
    ----------
    loop : asyncio.AbstractEventLoop
        The loop the consumer runs on.
    maxsize : int
        Items held at most; a ``put`` beyond it drops the oldest item.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, maxsize: int = 256) -> None:
        if maxsize < 1:
            raise ValueError(f"maxsize must be >= 1, got {maxsize}")
        self._loop = loop
        self._items: deque[T] = deque(maxlen=maxsize)
        self._lock = threading.Lock()
        self._ready = asyncio.Event()
        self._closed = False
        self.maxsize = maxsize
        self.dropped = 0
        """Items dropped because the consumer fell behind (oldest first)."""

    def put(self, item: T) -> None:
        """Add ``item`` from any thread without blocking (drops the oldest when full)."""
        with self._lock:
            if self._closed:
                return
            if len(self._items) == self.maxsize:
                self.dropped += 1
            wake = not self._items
            self._items.append(item)
        if wake:
            try:
                self._loop.call_soon_threadsafe(self._ready.set)
            except RuntimeError:  # the loop is closed: the consumer is gone
                pass

    def drain(self) -> list[T]:
        """Everything queued now, oldest first (no waiting)."""
        with self._lock:
            out = list(self._items)
            self._items.clear()
            self._ready.clear()
        return out

    async def get_batch(self, timeout_s: float | None = None) -> list[T]:
        """Wait until something is queued (or ``timeout_s``), then take it all."""
        if not self._items:
            try:
                await asyncio.wait_for(self._ready.wait(), timeout_s)
            except TimeoutError:
                return []
        return self.drain()

    def close(self) -> None:
        """Refuse further items (late callbacks after a disconnect are ignored)."""
        with self._lock:
            self._closed = True
            self._items.clear()

    def __len__(self) -> int:
        return len(self._items)
