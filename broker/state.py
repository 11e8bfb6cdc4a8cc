"""What the lifespan builds and the routers use, held in ``app.state`` and read through these
dependencies (nothing is built at import time).

One broker: `get_engine` and `get_bus` are its engine and the bus the engine publishes on, and
`get_readers_bus` is that bus too. A replica (docs/design.md, Replicas): the engine and its
bus exist only while it is the arbiter; its readers are served from the bus fed by the Redis
stream of every replica's events.
"""

from __future__ import annotations

from fastapi import Request

from broker.engine import Engine
from broker.errors import NoArbiter
from broker.events import EventBus


# async on purpose: FastAPI runs a plain `def` dependency in its thread pool, a thread hop per
# request for a lookup
async def get_engine(request: Request) -> Engine:
    engine: Engine | None = request.app.state.engine
    if engine is None:  # a replica's term ended while the request was on its way
        raise NoArbiter("this replica is not the arbiter (any more); try again")
    return engine


async def get_bus(request: Request) -> EventBus:
    bus: EventBus | None = request.app.state.bus
    if bus is None:
        raise NoArbiter("this replica is not the arbiter (any more); try again")
    return bus


async def get_readers_bus(request: Request) -> EventBus:
    bus: EventBus = request.app.state.readers_bus
    return bus
