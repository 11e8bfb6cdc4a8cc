"""What the lifespan builds and the routers use, held in ``app.state`` and read through these
dependencies (nothing is built at import time)."""

from __future__ import annotations

from fastapi import Request

from broker.engine import Engine
from broker.events import EventBus
from broker.live import LiveStore


def get_engine(request: Request) -> Engine:
    return request.app.state.engine


def get_bus(request: Request) -> EventBus:
    return request.app.state.bus


def get_store(request: Request) -> LiveStore:
    return request.app.state.store
