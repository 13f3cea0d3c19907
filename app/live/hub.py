"""Fan-out of estimates to WebSocket clients, in one process or across several over Redis.

Every estimate is serialised once. Each client has its own bounded queue
(:class:`Subscriber`, ``maxsize`` messages): when a browser reads too slowly the oldest
update is dropped for that client only, so a slow or dead browser never slows the
estimators or the other clients. Publishing never awaits.

With ``redis_url``, every estimate this process makes is also published on the Redis
channel :data:`CHANNEL` (and kept under ``flightmargin:live:last:{vehicle_id}`` for 60 s),
and the estimates other processes publish are delivered to this process's clients: a
browser connected to any server process sees every vehicle. The Redis writer has its own
bounded queue too; a Redis outage drops updates, it never blocks an estimator.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import uuid
from collections import deque
from typing import Any

from app.core.serial import json_safe

log = logging.getLogger(__name__)

CHANNEL = "flightmargin:live"
LAST_KEY = "flightmargin:live:last:"
LAST_TTL_S = 60


class Subscriber:
    """One client's queue: bounded, the oldest message dropped when full."""

    def __init__(self, vehicle_id: str | None, maxsize: int = 64) -> None:
        self.vehicle_id = vehicle_id
        self._queue: deque[str] = deque(maxlen=maxsize)
        self._ready = asyncio.Event()
        self.dropped = 0
        self.delivered = 0

    def push(self, text: str) -> None:
        if len(self._queue) == self._queue.maxlen:
            self.dropped += 1
        self._queue.append(text)
        self._ready.set()

    def pop_nowait(self) -> str | None:
        """The oldest queued message, or ``None`` if there is none (never waits)."""
        if not self._queue:
            return None
        self.delivered += 1
        return self._queue.popleft()

    async def get(self) -> str:
        while not self._queue:
            self._ready.clear()
            await self._ready.wait()
        self.delivered += 1
        return self._queue.popleft()


class Hub:
    """Latest estimate per vehicle, and delivery to subscribers (see the module docstring)."""

    def __init__(self, *, redis_url: str | None = None, client_queue: int = 64) -> None:
        self.redis_url = redis_url
        self.client_queue = client_queue
        self.origin = uuid.uuid4().hex[:12]
        self.latest: dict[str, dict[str, Any]] = {}
        self._latest_text: dict[str, str] = {}
        self._subs: set[Subscriber] = set()
        self._redis: Any = None
        self._outbox: deque[tuple[str, str]] = deque(maxlen=2000)
        self._outbox_ready = asyncio.Event()
        self._tasks: list[asyncio.Task[None]] = []
        self.remote_received = 0
        self.redis_dropped = 0

    # ------------------------------------------------------------------ lifecycle

    async def start(self) -> None:
        if self.redis_url is None:
            return
        import redis.asyncio as aioredis

        self._redis = aioredis.from_url(self.redis_url)
        await self._redis.ping()
        pubsub = self._redis.pubsub()
        await pubsub.subscribe(CHANNEL)
        self._tasks = [
            asyncio.create_task(self._listen(pubsub), name="hub-redis-listen"),
            asyncio.create_task(self._write(), name="hub-redis-write"),
        ]

    async def stop(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._tasks = []
        if self._redis is not None:
            await self._redis.aclose()
            self._redis = None

    # ------------------------------------------------------------------ clients

    def subscribe(self, vehicle_id: str | None = None) -> Subscriber:
        """A queue of one vehicle's estimates, or every vehicle's (``None``)."""
        sub = Subscriber(vehicle_id, self.client_queue)
        self._subs.add(sub)
        return sub

    def unsubscribe(self, sub: Subscriber) -> None:
        self._subs.discard(sub)

    @property
    def n_subscribers(self) -> int:
        return len(self._subs)

    # ------------------------------------------------------------------ publishing

    def publish(self, msg: dict[str, Any]) -> None:
        """Deliver an estimate made in this process (never blocks)."""
        text = json.dumps(json_safe(msg), allow_nan=False)
        vid = str(msg["vehicle_id"])
        self._deliver(vid, msg, text)
        if self._redis is not None:
            if len(self._outbox) == self._outbox.maxlen:
                self.redis_dropped += 1
            self._outbox.append((vid, text))
            self._outbox_ready.set()

    def _deliver(self, vid: str, msg: dict[str, Any] | None, text: str) -> None:
        if msg is not None:
            self.latest[vid] = msg
        self._latest_text[vid] = text
        for sub in self._subs:
            if sub.vehicle_id is None or sub.vehicle_id == vid:
                sub.push(text)

    def latest_text(self, vehicle_id: str) -> str | None:
        return self._latest_text.get(vehicle_id)

    async def get_latest(self, vehicle_id: str) -> dict[str, Any] | None:
        """This process's latest estimate of the vehicle, else the one kept in Redis."""
        text = self._latest_text.get(vehicle_id)
        if text is None and self._redis is not None:
            raw = await self._redis.get(LAST_KEY + vehicle_id)
            text = None if raw is None else raw.decode()
        return None if text is None else dict(json.loads(text))

    async def all_latest(self) -> dict[str, dict[str, Any]]:
        out = {vid: json.loads(t) for vid, t in self._latest_text.items()}
        if self._redis is not None:
            keys = [k async for k in self._redis.scan_iter(match=LAST_KEY + "*", count=500)]
            if keys:
                for key, raw in zip(keys, await self._redis.mget(keys), strict=True):
                    vid = key.decode()[len(LAST_KEY) :]
                    if raw is not None and vid not in out:
                        out[vid] = json.loads(raw)
        return out

    # ------------------------------------------------------------------ redis

    async def _write(self) -> None:
        while True:
            await self._outbox_ready.wait()
            self._outbox_ready.clear()
            batch = list(self._outbox)
            self._outbox.clear()
            if not batch:
                continue
            try:
                pipe = self._redis.pipeline(transaction=False)
                for vid, text in batch:
                    pipe.publish(CHANNEL, f"{self.origin}|{vid}|{text}")
                    pipe.set(LAST_KEY + vid, text, ex=LAST_TTL_S)
                await pipe.execute()
            except Exception as exc:  # a Redis outage drops updates, never blocks
                self.redis_dropped += len(batch)
                log.warning("publishing %d estimates on Redis failed: %s", len(batch), exc)
                await asyncio.sleep(0.5)

    async def _listen(self, pubsub: Any) -> None:
        while True:
            try:
                async for message in pubsub.listen():
                    if message.get("type") != "message":
                        continue
                    data = message["data"]
                    payload = data.decode() if isinstance(data, bytes) else str(data)
                    origin, vid, text = payload.split("|", 2)
                    if origin == self.origin:
                        continue
                    self.remote_received += 1
                    self._deliver(vid, None, text)
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                log.warning("Redis subscription lost (%s); resubscribing", exc)
                await asyncio.sleep(1.0)
                with contextlib.suppress(Exception):
                    await pubsub.subscribe(CHANNEL)
