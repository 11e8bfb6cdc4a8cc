"""Two of the engine's background workers, each with the state it needs and nothing more.

- `send_commands`: one car's device commands, sent in the order the dispatcher gave them;
- `LiveMirror`: the cars' latest snapshots, kept for the API and mirrored into the
  `LiveStore` best effort (a failed write is retried when the supervisor restarts the worker).
"""

from __future__ import annotations

import asyncio
import logging

from broker.core.effects import DeviceCommand, HoldDoor, PressFloor, ReleaseDoor
from broker.live import LiveStore
from broker.snapshots import CarSnapshot
from elevator_adapters.base import ElevatorAdapter
from elevator_adapters.exceptions import AdapterError

__all__ = ["LiveMirror", "send_commands"]

log = logging.getLogger(__name__)


async def send_commands(
    car_id: str, queue: asyncio.Queue[DeviceCommand], adapter: ElevatorAdapter
) -> None:
    while True:
        command = await queue.get()
        try:
            match command:
                case PressFloor(_, floor):
                    await adapter.press_floor(floor)
                case HoldDoor():
                    await adapter.hold_door()
                case ReleaseDoor():
                    await adapter.release_door()
        except AdapterError as exc:  # its health change reaches the dispatcher by the watch
            log.warning("%s: %s failed: %s", car_id, type(command).__name__, exc)


class LiveMirror:
    def __init__(self, store: LiveStore) -> None:
        self._store = store
        self.latest: dict[str, CarSnapshot] = {}
        self._unwritten: set[str] = set()
        self._wake = asyncio.Event()

    def update(self, view: CarSnapshot) -> None:
        self.latest[view.id] = view
        self._unwritten.add(view.id)
        self._wake.set()

    async def run(self) -> None:
        while True:
            await self._wake.wait()
            self._wake.clear()
            while self._unwritten:
                car_id = next(iter(self._unwritten))
                view = self.latest[car_id]
                self._wake.set()  # if the write fails, the restarted worker tries again
                await self._store.put_car(car_id, view.as_json())
                if self.latest[car_id] is view:  # else a newer one came meanwhile
                    self._unwritten.discard(car_id)
            self._wake.clear()
