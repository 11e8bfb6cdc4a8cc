"""The arbiter's events through the real Redis stream: a burst goes in order (one pipeline at
a time) and every replica's bus gets the same ids, the arbiter's own from its appends; an event
the stream refuses (an id at or below its last: a later term's) is skipped and the rest still
go; a term begins with its readers caught up, its process reads nothing of the stream while it
lasts, and reads on after it."""

from __future__ import annotations

import asyncio
import json
import uuid

import pytest

from broker.events import Event, EventBus, Rendered
from broker.replicas.fanout import BATCH, EventStream
from fleet_tasks import cancel_and_wait

pytestmark = pytest.mark.redis
REDIS = "redis://127.0.0.1:6379/0"


def car(n: int) -> Rendered:
    return Rendered(json.dumps({"id": f"E{n % 7}", "n": n}), None)


@pytest.fixture
async def stream():
    stream = EventStream(REDIS, prefix=f"test-{uuid.uuid4().hex[:8]}", size=100_000)
    try:
        yield stream
    finally:
        await stream._redis.delete(stream.key)
        await stream.aclose()


async def test_a_burst_reaches_every_replica_in_order(stream) -> None:
    own = await stream.readers_bus(queue_size=5000, replay_size=5000)
    arbiter = EventBus(epoch=1, queue_size=5000)
    async with arbiter.subscribe() as subscription, own.subscribe() as own_seen:
        appending = asyncio.create_task(stream.append(subscription, own))
        other = await stream.readers_bus(queue_size=5000, replay_size=5000)
        peer = EventStream(REDIS, prefix=stream.key.removesuffix(":events"), size=100_000)
        async with other.subscribe() as seen:
            feeding = asyncio.create_task(peer.feed(other))
            burst = 3 * BATCH + 17  # queued at once: several pipelines
            for n in range(burst):
                arbiter.publish("elevator", car(n))
            try:
                got = [await asyncio.wait_for(seen.next(), 10) for _ in range(burst)]
                mine = [await asyncio.wait_for(own_seen.next(), 10) for _ in range(burst)]
            finally:
                for task in (feeding, appending):
                    task.cancel()
                await asyncio.gather(feeding, appending, return_exceptions=True)
                await peer.aclose()
    assert [e.id for e in got] == [e.id for e in mine] == list(range(1, burst + 1))
    assert [json.loads(e.data.json)["n"] for e in got] == list(range(burst))
    assert [json.loads(e.data.json)["n"] for e in mine] == list(range(burst))


async def test_a_term_catches_up_reads_nothing_while_it_lasts_and_reads_on_after(stream) -> None:
    readers = await stream.readers_bus(queue_size=5000, replay_size=5000)
    earlier = [Event(i, "elevator", 0.0, car(i)) for i in range(1, BATCH + 8)]
    await stream._append(earlier, EventBus(epoch=1))  # an earlier arbiter's, not read yet
    async with readers.subscribe() as seen:
        epoch = await stream.begin_term(readers)  # (no feed yet: the catch-up alone)
        assert epoch == BATCH + 8
        feeding = asyncio.create_task(stream.feed(readers))
        try:
            term = EventBus(epoch=epoch)
            async with term.subscribe() as subscription:
                term.publish("elevator", car(0))
                term.close()
                await stream.append(subscription, readers)
            await asyncio.sleep(0.3)  # a read in flight would have ended by now
            stale = Event(epoch + 1, "elevator", 0.0, car(1))
            await stream._append([stale], EventBus(epoch=1))  # not this process's
            await asyncio.sleep(0.3)
            assert readers.last_id == epoch  # the term's own event, not read back; no stale
            stream.end_term()
            got = [await asyncio.wait_for(seen.next(), 5) for _ in range(epoch + 1)]
        finally:
            await cancel_and_wait(feeding)
    assert [e.id for e in got] == list(range(1, epoch + 2))


async def test_a_refused_event_is_skipped_and_the_rest_go(stream, caplog) -> None:
    later_term = Event(50, "elevator", 0.0, car(50))
    await stream._append([later_term], EventBus(epoch=1))
    events = [Event(i, "elevator", 0.0, car(i)) for i in (49, 50, 51, 52)]
    readers = EventBus(epoch=1)
    await stream._append(events, readers)  # 49 and 50 are at or below the stream's last
    assert [e.id for e in readers.since(50)] == [51, 52]  # only what the stream took
    entries = await stream._redis.xrange(stream.key)
    assert [entry_id for entry_id, _ in entries] == ["50-0", "51-0", "52-0"]
    refused = [r.getMessage() for r in caplog.records if "not appended" in r.getMessage()]
    assert len(refused) == 2 and "event 49" in refused[0] and "event 50" in refused[1]


async def test_what_a_term_still_holds_is_drained_before_it_ends(stream) -> None:
    arbiter = EventBus(epoch=1)
    async with arbiter.subscribe() as subscription:
        for n in range(BATCH + 3):
            arbiter.publish("elevator", car(n))
        arbiter.close()
        await stream.drain(subscription, EventBus(epoch=1))
    assert await stream.next_id() == BATCH + 4
