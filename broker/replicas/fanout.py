"""Every replica sees every event: the arbiter appends its bus's events to one Redis stream,
each replica's readers' bus is fed from it: a standby's by reading the stream (`feed`), the
arbiter's by its own appends (`append`: each event once Redis took it), so that it does not
read back what it wrote. `begin_term` stops the reading and catches the readers' bus up with
the stream before the term's first append; `end_term` lets the reading go on from there. The
readers' bus thus holds the stream's events, in the stream's order, on every replica.

The stream ``<prefix>:events`` holds entries ``<event id>-0`` (so the stream's order is the
ids' order and the ids are the same on every replica) with the fields ``kind``, ``at``,
``robot`` (whose ride, for ride events) and ``view`` (the data as the REST API shows it). It
keeps about `size` entries (``XADD ... MAXLEN ~``). A new arbiter numbers its events from the
stream's last id + 1 (`next_id`), so readers see consecutive ids across a takeover; on an
empty stream, from its bus's own epoch (microseconds of Unix time, `broker.events`), and a
reader that was waiting for that first event is not told of a gap (its position was 0).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from typing import Any

import redis.asyncio as redis
from redis.exceptions import RedisError, ResponseError

from broker.events import BusClosed, Event, EventBus, Rendered, Subscription
from broker.stream import view_json

__all__ = ["EventStream"]

log = logging.getLogger(__name__)

BACKOFF_MAX_S = 2.0
BATCH = 500  # events appended in one round trip, at most


def _id(entry_id: str) -> int:
    return int(entry_id.split("-", 1)[0])


class EventStream:
    def __init__(self, url: str, *, prefix: str, size: int) -> None:
        self._redis = redis.from_url(
            url, decode_responses=True, socket_timeout=5.0, socket_connect_timeout=2.0
        )
        self.key = f"{prefix}:events"
        self._size = size
        self._reading = asyncio.Event()  # cleared while this process's term appends
        self._reading.set()

    async def next_id(self) -> int | None:
        """The id after the stream's last entry; None if the stream is empty."""
        last: Any = await self._redis.xrevrange(self.key, count=1)
        return _id(last[0][0]) + 1 if last else None

    async def readers_bus(self, *, queue_size: int, replay_size: int) -> EventBus:
        """A bus holding the stream's last `replay_size` events, for `feed`."""
        count = max(replay_size, 1)
        newest: Any = await self._redis.xrevrange(self.key, count=count)
        entries = list(reversed(newest))
        if not entries:  # no event yet: the first one comes after 0 (`stream.py`: no gap)
            return EventBus(queue_size=queue_size, replay_size=replay_size, epoch=1)
        bus = EventBus(queue_size=queue_size, replay_size=replay_size, epoch=_id(entries[0][0]))
        for entry_id, fields in entries:
            bus.add(_event(entry_id, fields))
        return bus

    async def feed(self, bus: EventBus) -> None:
        """Add the stream's new entries to `bus`, until cancelled (Redis errors: retried), but
        not during a term of this process (`begin_term`, `end_term`)."""
        delay = 0.05
        while True:
            await self._reading.wait()
            try:
                await self._read(bus, block_ms=1000)
            except (RedisError, OSError) as exc:
                log.warning("event stream: %s; reading again in %.2f s", exc, delay)
                await asyncio.sleep(delay)
                delay = min(BACKOFF_MAX_S, delay * 2)
                continue
            delay = 0.05

    async def begin_term(self, readers: EventBus) -> int | None:
        """Before a term appends: stop `feed`, add what the stream holds after `readers`'s
        last event to it, and return the id the term's events start at (None: the stream is
        empty). A feed's read still in flight adds nothing twice and leaves no gap: every
        read starts at or before the bus's last event and `add` takes only later ids."""
        self._reading.clear()
        try:
            while await self._read(readers, block_ms=None) == BATCH:
                pass
            return await self.next_id()
        except BaseException:
            self._reading.set()
            raise

    def end_term(self) -> None:
        """The term's appends are over: `feed` reads on from the readers' bus's last event."""
        self._reading.set()

    async def _read(self, bus: EventBus, *, block_ms: int | None) -> int:
        """One XREAD after the bus's last event (blocking up to `block_ms`): its entries
        added to the bus; how many it returned."""
        answer: Any = await self._redis.xread(
            {self.key: f"{bus.last_id}-0"}, count=BATCH, block=block_ms
        )
        read = 0
        for _, entries in answer:
            read += len(entries)
            for entry_id, fields in entries:
                if _id(entry_id) > bus.last_id:
                    bus.add(_event(entry_id, fields))
        return read

    async def append(self, subscription: Subscription, readers: EventBus) -> None:
        """Append the subscription's events, in order, until cancelled (an arbiter's term)
        or the bus closes (the broker stops; `drain` appends what is left): those queued
        meanwhile go together, in one round trip. Each one Redis took is added to `readers`."""
        with contextlib.suppress(BusClosed):
            while True:
                events = [await subscription.next()]
                events += _queued(subscription, BATCH - 1)
                await self._append(events, readers)

    async def drain(self, subscription: Subscription, readers: EventBus) -> None:
        """Append what the subscription still holds (a term that ends)."""
        while events := _queued(subscription, BATCH):
            await self._append(events, readers)

    async def _append(self, events: list[Event], readers: EventBus) -> None:
        """One pipeline of XADDs, in order. A Redis error retries them all, so the order
        holds; an event refused (an id at or below the stream's last: a later term's, or one
        this pipeline appended before its connection broke) is logged and skipped."""
        delay, retried = 0.05, False
        while True:
            pipe = self._redis.pipeline(transaction=False)
            for event in events:
                pipe.xadd(
                    self.key, _fields(event), id=f"{event.id}-0", maxlen=self._size,
                    approximate=True,
                )  # fmt: skip
            try:
                results = await pipe.execute(raise_on_error=False)
            except (RedisError, OSError) as exc:
                log.warning("event stream: %s; appending again in %.2f s", exc, delay)
                await asyncio.sleep(delay)
                delay, retried = min(BACKOFF_MAX_S, delay * 2), True
                continue
            for event, result in zip(events, results, strict=True):
                if isinstance(result, ResponseError):
                    level = logging.WARNING if retried else logging.ERROR
                    log.log(level, "event %d not appended to the stream: %s", event.id, result)
                elif event.id > readers.last_id:
                    readers.add(event)
            return

    async def ping(self) -> None:
        await self._redis.ping()

    async def aclose(self) -> None:
        await self._redis.aclose()


def _queued(subscription: Subscription, most: int) -> list[Event]:
    """Up to `most` events the subscription holds now (none past the bus's close)."""
    events: list[Event] = []
    queue = subscription.queue
    while len(events) < most and not queue.empty():
        event = queue.get_nowait()
        if event is None:  # the bus was closed: `next` raises from here on
            queue.put_nowait(None)
            break
        events.append(event)
    return events


def _fields(event: Event) -> dict[Any, Any]:
    return {
        "kind": event.kind,
        "at": repr(event.at),
        "robot": event.data.robot_id if event.kind == "ride" else "",
        "view": view_json(event),
    }


def _event(entry_id: str, fields: dict[str, str]) -> Event:
    robot = fields.get("robot") or None
    return Event(
        _id(entry_id), fields["kind"], float(fields["at"]), Rendered(fields["view"], robot)
    )
