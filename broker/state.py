"""What the lifespan builds and the routers use, held in ``app.state`` and read through these
dependencies (nothing is built at import time)."""

from __future__ import annotations

from fastapi import Request

from broker.engine import Engine
from broker.events import EventBus


# async on purpose: FastAPI runs a plain `def` dependency in its thread pool, a thread hop per
# request for a lookup
async def get_engine(request: Request) -> Engine:
    engine: Engine = request.app.state.engine
    return engine


async def get_bus(request: Request) -> EventBus:
    bus: EventBus = request.app.state.bus
    return bus
