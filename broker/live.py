"""Live state the API reads: each car's view (mode, health, floor estimate, doors, plan).

The dispatcher (the pure core) is the one writer; after every step the engine puts what
changed here, and the routers read from here. `LiveStore` is the small interface; `MemoryStore`
keeps it in the process (the default, one broker); `RedisStore` keeps it in Redis, so that
other processes (a second API replica, the dashboard's server, an operator's script) read the
same live state. Only one broker process drives the cars (one dispatcher); the store shares
what it knows.
"""

from __future__ import annotations

import json
from typing import Any, Protocol

import redis.asyncio as redis


class LiveStore(Protocol):
    async def put_car(self, elevator_id: str, view: dict[str, Any]) -> None: ...

    async def car(self, elevator_id: str) -> dict[str, Any] | None: ...

    async def cars(self) -> dict[str, dict[str, Any]]: ...

    async def aclose(self) -> None: ...


class MemoryStore:
    """`LiveStore` in this process's memory."""

    def __init__(self) -> None:
        self._cars: dict[str, dict[str, Any]] = {}

    async def put_car(self, elevator_id: str, view: dict[str, Any]) -> None:
        self._cars[elevator_id] = view

    async def car(self, elevator_id: str) -> dict[str, Any] | None:
        return self._cars.get(elevator_id)

    async def cars(self) -> dict[str, dict[str, Any]]:
        return dict(self._cars)

    async def aclose(self) -> None:
        self._cars.clear()


class RedisStore:
    """`LiveStore` in Redis: the hash ``<prefix>:cars``, one JSON value per car."""

    def __init__(self, url: str, *, prefix: str = "fleet-broker") -> None:
        self._redis = redis.from_url(url, decode_responses=True)
        self._cars_key = f"{prefix}:cars"

    async def put_car(self, elevator_id: str, view: dict[str, Any]) -> None:
        await self._redis.hset(self._cars_key, elevator_id, json.dumps(view))

    async def car(self, elevator_id: str) -> dict[str, Any] | None:
        raw = await self._redis.hget(self._cars_key, elevator_id)
        return None if raw is None else json.loads(raw)

    async def cars(self) -> dict[str, dict[str, Any]]:
        return {k: json.loads(v) for k, v in (await self._redis.hgetall(self._cars_key)).items()}

    async def aclose(self) -> None:
        await self._redis.aclose()
