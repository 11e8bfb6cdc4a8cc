"""One process as one of several replicas (docs/design.md, Replicas): `replica_process` runs,
for the app's lifespan, its readers' bus fed from the Redis stream, its lease, and the terms in
which it drives the cars (`drive`, the app's: the engine, adapters and zenoh side)."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from functools import partial
from typing import Protocol

import httpx
from fastapi import FastAPI
from sqlalchemy.ext.asyncio import AsyncEngine

from broker.config import Settings
from broker.engine import Engine
from broker.events import EventBus, Subscription
from broker.outbox import Fence
from broker.replicas.fanout import EventStream
from broker.replicas.lease import Lease
from broker.replicas.replica import Replica
from broker.stream import render
from fleet_tasks import Supervisor, cancel_and_wait

__all__ = ["Driving", "replica_process"]

DRAIN_S = 0.5  # a term that ends gives its last events this long to reach the stream


class Driving(Protocol):
    engine: Engine
    followers: Supervisor

    async def stop(self, *, flush: bool = True) -> None: ...


@asynccontextmanager
async def replica_process(
    app: FastAPI,
    settings: Settings,
    db: AsyncEngine,
    drive: Callable[[EventBus, Fence], Awaitable[Driving]],
) -> AsyncIterator[None]:
    """This process as one replica: its readers' bus fed from the stream, its lease kept; it
    drives the cars (`drive`) while it is the arbiter (docs/design.md, Replicas)."""
    options, events = settings.replica, settings.events
    assert settings.live.redis_url is not None  # replica_problem
    stream = EventStream(
        settings.live.redis_url, prefix=settings.live.redis_prefix, size=options.stream_size
    )
    lease = Lease(
        db, name=app.state.site.name, me=options.id, url=options.advertise_url,
        ttl_s=options.lease_ttl_s,
    )  # fmt: skip
    readers = app.state.readers_bus = await stream.readers_bus(
        queue_size=events.queue_size, replay_size=events.replay_size
    )
    app.state.engine = app.state.bus = app.state.driving = None
    app.state.stream = stream
    app.state.forwarder = httpx.AsyncClient(timeout=options.forward_timeout_s)

    class Term:
        def __init__(
            self,
            driving: Driving,
            appending: asyncio.Task[None],
            events: Subscription,
            stack: contextlib.AsyncExitStack,
        ) -> None:
            self.driving, self._appending, self._events = driving, appending, events
            self._stack = stack  # holds the subscription

        async def stop(self) -> None:
            app.state.engine = app.state.bus = app.state.driving = None
            await self.driving.stop(flush=False)
            await cancel_and_wait(self._appending)
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(DRAIN_S):
                    await stream.drain(self._events, readers)
            await self._stack.aclose()

    async def start_term(epoch: int) -> Term:
        stack = contextlib.AsyncExitStack()
        stack.callback(stream.end_term)  # (the last to run)
        try:
            bus = EventBus(
                queue_size=events.queue_size,
                replay_size=events.replay_size,
                epoch=await stream.begin_term(readers),
                render=render,
            )
            subscription = await stack.enter_async_context(bus.subscribe())
            appending = asyncio.create_task(
                stream.append(subscription, readers), name="stream-append"
            )
            stack.push_async_callback(cancel_and_wait, appending)
            driving = await drive(bus, lease.fence(epoch))
        except BaseException:
            await stack.aclose()
            raise
        app.state.engine, app.state.bus, app.state.driving = driving.engine, bus, driving
        return Term(driving, appending, subscription, stack)

    replica = Replica(lease=lease, settings=options, start_term=start_term)
    app.state.replica = replica
    tasks = Supervisor()
    tasks.spawn("token-usage", app.state.authenticator.run)
    tasks.spawn("event-feed", partial(stream.feed, readers))
    tasks.spawn("replica", replica.run)
    app.state.tasks = tasks
    try:
        yield
    finally:
        await tasks.aclose()
        await app.state.forwarder.aclose()
        await stream.aclose()
