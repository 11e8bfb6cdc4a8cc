"""Three of the engine's background workers, each with the state it needs and nothing more.

- `send_commands`: one car's device commands, sent in the order the dispatcher gave them;
- `LiveMirror`: the cars' latest snapshots, kept for the API and mirrored into the
  `LiveStore` best effort (a failed write is retried when the supervisor restarts the worker);
- `ModelSaver`: what the cars' floor estimators learnt, saved to the database when it
  changed, at most every `every_s` seconds, best effort; and read back on a restart.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Mapping
from datetime import UTC, datetime

from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.core.car import Car
from broker.core.dispatcher import Dispatcher
from broker.core.effects import DeviceCommand, HoldDoor, PressFloor, ReleaseDoor
from broker.core.learnt import StoredModel, learnt
from broker.elevators.service import CarModel, load_car_models, save_car_models
from broker.live import LiveStore
from broker.snapshots import CarSnapshot
from elevator_adapters.base import ElevatorAdapter
from elevator_adapters.exceptions import AdapterError
from fleet_tasks import Clock

__all__ = ["LiveMirror", "ModelSaver", "send_commands"]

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
            while self._unwritten:  # every car changed since the last write, in one
                views = {car_id: self.latest[car_id] for car_id in self._unwritten}
                self._wake.set()  # if the write fails, the restarted worker tries again
                await self._store.put_cars({c: view.as_json() for c, view in views.items()})
                written = [c for c, view in views.items() if self.latest[c] is view]
                self._unwritten.difference_update(written)  # a car changed meanwhile stays
            self._wake.clear()


class ModelSaver:
    """The cars' learnt models, saved when their estimator's `version` changed.

    `note(cars)` runs after every engine step, under its lock, with the cars the step changed
    (a model changes only with its car, `stops.at_floor`; the first step, the restore, names
    every car, so the versions it started with are known): it only compares version counters
    and, for a car whose model changed, takes a copy of it (plain data). `run` writes
    the copies at most every `every_s` seconds, outside the lock; a failed write keeps them
    and raises, and the supervisor restarts the worker with backoff: rides never wait for it.
    """

    def __init__(
        self, sessionmaker: async_sessionmaker[AsyncSession], clock: Clock, *, every_s: float = 2.0
    ) -> None:
        self._sessionmaker, self._clock, self.every_s = sessionmaker, clock, every_s
        self._seen: dict[str, int] = {}
        self._unsaved: dict[str, CarModel] = {}
        self._wake = asyncio.Event()
        self.loaded: dict[str, StoredModel] = {}

    async def load(self, car_ids: list[str]) -> None:
        """Read what an earlier run saved for these cars (its times into control time)."""
        async with self._sessionmaker() as session:
            rows = await load_car_models(session)
        self.loaded = {
            car_id: StoredModel(
                row.model,
                row.floor,
                None
                if row.verified_at is None
                else self._clock.from_wall(row.verified_at.timestamp()),
            )
            for car_id, row in rows.items()
            if car_id in car_ids
        }

    def restore(self, dispatcher: Dispatcher, *, now: float) -> None:
        """Give the dispatcher what was loaded (under the engine's lock, before the rides);
        what it ignores is logged with the reason."""
        for why in dispatcher.restore_models(self.loaded, now=now):
            log.warning("stored car model: %s", why)
        restored = sorted(c for c, m in self.loaded.items() if m.learnt is not None)
        log.info("stored car models read: %s", ", ".join(restored) or "none")

    def note(self, cars: Mapping[str, Car]) -> None:
        for car_id, car in cars.items():
            e = car.estimator
            seen = self._seen.setdefault(car_id, e.version)  # what it started with is saved
            if e.version == seen:
                continue
            self._seen[car_id] = e.version
            floor, at = e.last_verified or (None, None)
            wall = None if at is None else datetime.fromtimestamp(self._clock.to_wall(at), UTC)
            self._unsaved[car_id] = CarModel(learnt(e), floor, wall)
            self._wake.set()

    async def run(self) -> None:
        while True:
            await self._wake.wait()
            await self.save()
            await asyncio.sleep(self.every_s)

    async def flush(self) -> None:
        """On the way out: what is not saved yet, best effort (never a failed stop)."""
        try:
            async with asyncio.timeout(5.0):
                await self.save()
        except Exception as exc:
            log.warning("car models not saved on stop: %r", exc)

    async def save(self) -> None:
        """Write what is not saved yet; what fails to be written stays for the next try."""
        batch = dict(self._unsaved)
        if batch:
            async with self._sessionmaker() as session:
                await save_car_models(session, batch)
                await session.commit()
        for car_id, model in batch.items():
            if self._unsaved.get(car_id) is model:  # else a newer one came meanwhile
                del self._unsaved[car_id]
        if not self._unsaved:
            self._wake.clear()
