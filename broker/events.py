"""The broker's event stream: every state change, to every subscriber.

`EventBus.publish` never blocks the broker: each subscriber has a bounded queue, and one that
falls that far behind loses its oldest events; `Subscription.dropped` counts them so the
stream can tell the client (an SSE ``lagged`` event). Events are numbered in order.
"""

from __future__ import annotations

import asyncio
import itertools
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, slots=True)
class Event:
    id: int
    kind: str  # "ride" (a core `Ride`, in wall time) or "elevator" (a `CarSnapshot`)
    at: float  # Unix time it was published
    data: Any = None


class Subscription:
    def __init__(self, size: int) -> None:
        self.queue: asyncio.Queue[Event] = asyncio.Queue(size)
        self.dropped = 0

    def offer(self, event: Event) -> None:
        if self.queue.full():
            self.queue.get_nowait()
            self.dropped += 1
        self.queue.put_nowait(event)

    async def next(self) -> Event:
        return await self.queue.get()


class EventBus:
    def __init__(self, *, queue_size: int = 1000) -> None:
        self._queue_size = queue_size
        self._subscriptions: set[Subscription] = set()
        self._ids = itertools.count(1)

    def publish(self, kind: str, data: Any) -> Event:
        event = Event(next(self._ids), kind, time.time(), data)
        for subscription in self._subscriptions:
            subscription.offer(event)
        return event

    @asynccontextmanager
    async def subscribe(self) -> AsyncIterator[Subscription]:
        subscription = Subscription(self._queue_size)
        self._subscriptions.add(subscription)
        try:
            yield subscription
        finally:
            self._subscriptions.discard(subscription)

    @property
    def subscribers(self) -> int:
        return len(self._subscriptions)
