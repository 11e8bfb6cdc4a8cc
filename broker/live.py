"""A mirror of the live cars for other processes: each car's view as JSON.

The engine keeps the live state in memory and its own API reads it there; it mirrors every
car's latest snapshot into a `LiveStore`, best effort, from a task of its own (a store that
fails is retried and shown in ``/readyz``, never in a request's way). `MemoryStore` keeps it in
the process (the default, one broker); `RedisStore` keeps it in Redis, where other processes
(an operator's script, a dashboard's server, later other replicas) read the same views.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any, Protocol

import redis.asyncio as redis


class LiveStore(Protocol):
    async def put_cars(self, views: Mapping[str, dict[str, Any]]) -> None:
        """Write these cars' views (by elevator id) at once."""

    async def car(self, elevator_id: str) -> dict[str, Any] | None: ...

    async def cars(self) -> dict[str, dict[str, Any]]: ...

    async def ping(self) -> None:
        """Raise if the store cannot be reached."""

    async def clear(self) -> None:
        """Forget every view."""

    async def aclose(self) -> None: ...


class MemoryStore:
    """`LiveStore` in this process's memory."""

    def __init__(self) -> None:
        self._cars: dict[str, dict[str, Any]] = {}

    async def put_cars(self, views: Mapping[str, dict[str, Any]]) -> None:
        self._cars.update(views)

    async def car(self, elevator_id: str) -> dict[str, Any] | None:
        return self._cars.get(elevator_id)

    async def cars(self) -> dict[str, dict[str, Any]]:
        return dict(self._cars)

    async def ping(self) -> None:
        return None

    async def clear(self) -> None:
        self._cars.clear()

    async def aclose(self) -> None:
        self._cars.clear()


class RedisStore:
    """`LiveStore` in Redis: the hash ``<prefix>:cars``, one JSON value per car."""

    def __init__(self, url: str, *, prefix: str = "fleet-broker") -> None:
        # bounded waits: a store that hangs must fail a write, not stall the mirror forever
        self._redis = redis.from_url(
            url, decode_responses=True, socket_timeout=2.0, socket_connect_timeout=2.0
        )
        self._cars_key = f"{prefix}:cars"

    async def put_cars(self, views: Mapping[str, dict[str, Any]]) -> None:
        if views:  # one HSET of every field: one round trip, applied at once
            fields: dict[Any, Any] = {car_id: json.dumps(v) for car_id, v in views.items()}
            await self._redis.hset(self._cars_key, mapping=fields)

    async def car(self, elevator_id: str) -> dict[str, Any] | None:
        raw = await self._redis.hget(self._cars_key, elevator_id)
        return None if raw is None else json.loads(raw)

    async def cars(self) -> dict[str, dict[str, Any]]:
        views = await self._redis.hgetall(self._cars_key)  # str keys: decode_responses=True
        return {str(k): json.loads(v) for k, v in views.items()}

    async def ping(self) -> None:
        await self._redis.ping()

    async def clear(self) -> None:
        await self._redis.delete(self._cars_key)

    async def aclose(self) -> None:
        await self._redis.aclose()
