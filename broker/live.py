"""Live state the API reads: each car's view and queue, each robot's last heartbeat.

The dispatcher (the pure core) is the one writer; after every step the engine puts what
changed here, and the routers read from here. `LiveStore` is the small interface; `MemoryStore`
keeps it in the process (the default, one broker), so that a Redis-backed store can let several
broker replicas serve the same live state without the core changing.
"""

from __future__ import annotations

from typing import Any, Protocol


class LiveStore(Protocol):
    async def put_car(self, elevator_id: str, view: dict[str, Any]) -> None: ...

    async def car(self, elevator_id: str) -> dict[str, Any] | None: ...

    async def cars(self) -> dict[str, dict[str, Any]]: ...

    async def put_robot(self, robot_id: str, view: dict[str, Any]) -> None: ...

    async def robots(self) -> dict[str, dict[str, Any]]: ...

    async def aclose(self) -> None: ...


class MemoryStore:
    """`LiveStore` in this process's memory."""

    def __init__(self) -> None:
        self._cars: dict[str, dict[str, Any]] = {}
        self._robots: dict[str, dict[str, Any]] = {}

    async def put_car(self, elevator_id: str, view: dict[str, Any]) -> None:
        self._cars[elevator_id] = view

    async def car(self, elevator_id: str) -> dict[str, Any] | None:
        return self._cars.get(elevator_id)

    async def cars(self) -> dict[str, dict[str, Any]]:
        return dict(self._cars)

    async def put_robot(self, robot_id: str, view: dict[str, Any]) -> None:
        self._robots[robot_id] = view

    async def robots(self) -> dict[str, dict[str, Any]]:
        return dict(self._robots)

    async def aclose(self) -> None:
        self._cars.clear()
        self._robots.clear()
