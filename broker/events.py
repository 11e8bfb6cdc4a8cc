"""The broker's event stream: every state change, to every subscriber, with a bounded history.

Ids: a process numbers its events consecutively from its epoch, the microseconds of Unix time
when its bus was made, so the ids of a process that starts later are all larger than any id of
an earlier one (as long as a process publishes fewer than a million events a second on average
and the wall clock does not step back across a restart), and an id tells whether it is one of
this process's.

Replicas (docs/design.md, Replicas): an arbiter's bus starts at the id after the last one in
the shared Redis stream (`epoch`), so ids go on consecutively across takeovers; every replica's
readers are served by a bus fed from that stream (`add`, the stream's ids as they are).

`EventBus.publish` never blocks the broker: each subscriber has a bounded queue, and one that
falls that far behind loses its oldest events (`Subscription.dropped` counts them; a reader
sees the gap in the ids). The bus also keeps the last `replay_size` events, so that a reader
that reconnects with the id of the last event it saw gets the ones after it (`subscribe`).

A bus given `render` renders each event's data once, as it is published, for every reader
(the SSE streams, zenoh, the replicas' stream), and keeps only that rendering in its history:
ten thousand kept rides are then ten thousand strings, not some hundred thousand objects for
the garbage collector's full scans to walk (10-20 ms pauses at a thousand robots).
"""

from __future__ import annotations

import asyncio
import bisect
import time
from collections import deque
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any, Literal


class BusClosed(Exception):
    """The bus is closed (the server is shutting down): a subscription has no more events."""


@dataclass(frozen=True, slots=True)
class Event:
    id: int
    # "ride" (a core `Ride`, in wall time), "elevator" (a `CarSnapshot`), "alert"; or any of
    # them `Rendered` (a replica's stream)
    kind: str
    at: float  # Unix time it was published
    data: Any = None
    json: str | None = None  # `data` as the API shows it, if the bus renders (`EventBus`)


@dataclass(frozen=True, slots=True)
class Rendered:
    """An event's data as the API shows it (JSON), from another replica (`add`)."""

    json: str
    robot_id: str | None  # whose ride it is (ride events)


@dataclass(frozen=True, slots=True)
class Missed:
    """Why a subscription cannot replay what came after the id it was given: the id is older
    than the history (`dropped` events are gone) or not one of this process's (``None``)."""

    reason: Literal["too_old", "unknown_id"]
    dropped: int | None


class Subscription:
    """What one reader is sent: `replay` (the kept events after its id), then the live ones
    from a queue of at most `size` events that drops its oldest when full."""

    def __init__(self, size: int, *, position: int) -> None:
        self.queue: asyncio.Queue[Event | None] = asyncio.Queue(size)  # None: the bus closed
        self.dropped = 0
        self.position = position  # the id the live events follow (the last replayed or skipped)
        self.replay: list[Event] = []
        self.missed: Missed | None = None

    def offer(self, event: Event | None) -> None:
        if self.queue.full():
            self.queue.get_nowait()
            self.dropped += 1
        self.queue.put_nowait(event)

    async def next(self) -> Event:
        """The next event; `BusClosed` once the bus is closed (and ever after)."""
        event = await self.queue.get()
        if event is None:
            self.queue.put_nowait(None)
            raise BusClosed
        return event


def _kept(event: Event) -> Event:
    """What the history keeps of an event: its rendering alone, once it has one."""
    if event.json is None or isinstance(event.data, Rendered):
        return event
    robot_id = event.data.robot_id if event.kind == "ride" else None
    return Event(event.id, event.kind, event.at, Rendered(event.json, robot_id), event.json)


class EventBus:
    def __init__(
        self,
        *,
        queue_size: int = 1000,
        replay_size: int = 10_000,
        epoch: int | None = None,
        render: Callable[[str, Any], str] | None = None,
    ) -> None:
        self._queue_size, self._render = queue_size, render
        self._subscriptions: set[Subscription] = set()
        # the first id of this process
        self.epoch = time.time_ns() // 1000 if epoch is None else epoch
        self._last = self.epoch - 1
        self._history: deque[Event] = deque(maxlen=replay_size)
        self.closed = False

    def close(self) -> None:
        """End every subscription, now and to come (`BusClosed`): a server that shuts down
        ends its event streams instead of waiting for their readers to leave."""
        self.closed = True
        for subscription in self._subscriptions:
            subscription.offer(None)

    @property
    def last_id(self) -> int:
        """The id of the last event published (``epoch - 1`` before the first)."""
        return self._last

    def publish(self, kind: str, data: Any) -> Event:
        rendered = None if self._render is None else self._render(kind, data)
        event = Event(self._last + 1, kind, time.time(), data, rendered)
        self.add(event)
        return event

    def add(self, event: Event) -> None:
        """Publish an event numbered elsewhere (a replica's stream); ids only go up."""
        if event.id <= self._last:
            raise ValueError(f"event {event.id} is not after {self._last}")
        self._last = event.id
        self._history.append(_kept(event))
        for subscription in self._subscriptions:
            subscription.offer(event)

    def since(self, last_id: int) -> list[Event] | Missed:
        """The kept events after `last_id`, or why they are not all kept."""
        if not self.epoch - 1 <= last_id <= self._last:
            return Missed("unknown_id", None)
        oldest = self._history[0].id if self._history else self._last + 1
        if last_id < oldest - 1:
            return Missed("too_old", self._last - last_id)
        kept = list(self._history)  # ids increase, not always by one (`add`)
        return kept[bisect.bisect_right(kept, last_id, key=lambda e: e.id) :]

    @asynccontextmanager
    async def subscribe(self, *, last_id: int | None = None) -> AsyncIterator[Subscription]:
        """A subscription to the events after `last_id` (default: after the last published).
        Its replay and its queue are taken together, so nothing is missed or sent twice."""
        subscription = Subscription(self._queue_size, position=self._last)
        if last_id is not None:
            kept = self.since(last_id)
            if isinstance(kept, Missed):
                subscription.missed = kept
            else:
                subscription.replay = kept
        self._subscriptions.add(subscription)
        if self.closed:
            subscription.offer(None)
        try:
            yield subscription
        finally:
            self._subscriptions.discard(subscription)

    @property
    def subscribers(self) -> int:
        return len(self._subscriptions)
