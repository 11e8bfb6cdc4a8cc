"""The engine: the imperative shell around the dispatcher.

It runs every input through the pure `Dispatcher` under one lock, with the wall clock as `now`,
and carries out the effects: rides saved with their history (and retried if the database
failed), device commands queued to each car's adapter in order, live views put in the
`LiveStore`, and every change published on the `EventBus`. It also runs the clock (`tick`),
watches each adapter's health and feedback, and on start resumes the rides a previous run left.
"""

from __future__ import annotations

import asyncio
import logging
import time
import uuid
from collections.abc import Callable, Mapping
from typing import Any

from sqlalchemy import select
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.config import Settings
from broker.core.car import Car, Mode
from broker.core.config import DispatchConfig, Policy
from broker.core.dispatcher import Dispatcher
from broker.core.effects import (
    CarChanged,
    DeviceCommand,
    Effect,
    HoldDoor,
    PressFloor,
    ReleaseDoor,
    RideChanged,
)
from broker.core.holds import HoldCaps
from broker.core.inputs import DoorState, Health
from broker.core.ride import Ride
from broker.elevators.models import ElevatorRow
from broker.events import EventBus
from broker.live import LiveStore
from broker.rides import service as rides
from broker.rides.schemas import RideOut
from elevator_adapters.base import ElevatorAdapter
from elevator_adapters.exceptions import AdapterError
from elevator_adapters.tasks import cancel_and_wait
from site_model import Site

log = logging.getLogger(__name__)

Step = Callable[[float], list[Effect]]


def dispatch_config(settings: Settings) -> DispatchConfig:
    return DispatchConfig(
        policy=Policy(settings.scheduler.policy),
        holds=HoldCaps(
            request_s=settings.holds.request_s, stop_total_s=settings.holds.stop_total_s
        ),
        lease_ttl_s=settings.leases.ttl_s,
        ageing_per_s=settings.scheduler.ageing_per_s,
    )


def car_view(car: Car, dispatcher: Dispatcher) -> dict[str, Any]:
    estimate = car.floor
    return {
        "id": car.id,
        "floors": list(car.spec.floors),
        "mode": car.mode.value,
        "mode_reason": car.mode_reason,
        "adapter": dispatcher.site.elevator(car.id).adapter.type,
        "health": car.health,
        "assignable": car.assignable,
        "phase": car.phase.value,
        "door": car.door.value,
        "door_held": car.door_held,
        "pressed_floors": sorted(car.asked),
        "motion": car.motion,
        "holders": sorted(car.holds.grants),
        "floor": {
            "value": estimate.value,
            "confidence": round(estimate.confidence, 4),
            "source": estimate.source,
        },
        "capacity": {"robots": car.spec.robots, "area_m2": car.spec.area_m2},
        "riders": [
            r.id
            for r in dispatcher.rides.values()
            if r.elevator_id == car.id and r.state.robot_in_car
        ],
        "plan": [
            {"floor": s.floor, "pickups": list(s.pickups), "dropoffs": list(s.dropoffs)}
            for s in car.plan
        ],
    }


class Engine:
    def __init__(
        self,
        *,
        site: Site,
        settings: Settings,
        sessionmaker: async_sessionmaker[AsyncSession],
        bus: EventBus,
        store: LiveStore,
        adapters: Mapping[str, ElevatorAdapter],
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.site = site
        self.settings = settings
        self.dispatcher = Dispatcher(
            site, dispatch_config(settings), new_id=lambda: str(uuid.uuid4())
        )
        self._sessionmaker = sessionmaker
        self._bus = bus
        self._store = store
        self._adapters = dict(adapters)
        self.clock = clock
        self._lock = asyncio.Lock()
        self._unsaved: dict[str, Ride] = {}
        self._commands: dict[str, asyncio.Queue[DeviceCommand]] = {
            car_id: asyncio.Queue() for car_id in self._adapters
        }
        self._tasks: list[asyncio.Task[None]] = []
        self.started = False

    # ------------------------------------------------------------------ life

    async def start(self) -> None:
        async with self._sessionmaker() as session:
            modes = await self._load_modes(session)
            active = await rides.active_rides(session)
            await session.commit()
        now = self.clock()
        for elevator_id, (mode, reason) in modes.items():
            if mode is not Mode.normal:
                self.dispatcher.set_mode(
                    elevator_id=elevator_id,
                    mode=mode,
                    reason=reason or "",
                    actor="restore",
                    now=now,
                )
        async with self._lock:
            await self._apply(self.dispatcher.restore(active, now=now))
            await self._apply([CarChanged(car_id) for car_id in self.dispatcher.cars])
        for car_id, adapter in self._adapters.items():
            adapter.start()
            self._spawn(self._watch(car_id, adapter), f"watch-{car_id}")
            self._spawn(self._run_commands(car_id, adapter), f"commands-{car_id}")
        self._spawn(self._ticker(), "ticker")
        self.started = True
        log.info(
            "engine started: %d cars, %d rides resumed", len(self.dispatcher.cars), len(active)
        )

    async def stop(self) -> None:
        await cancel_and_wait(*self._tasks)
        self._tasks.clear()
        for adapter in self._adapters.values():
            await adapter.aclose()
        async with self._lock:
            await self._save()
        self.started = False

    def _spawn(self, coro: Any, name: str) -> None:
        self._tasks.append(asyncio.create_task(coro, name=name))

    # ------------------------------------------------------------------ steps

    async def step(self, fn: Step) -> list[Effect]:
        """Run one input through the dispatcher and carry out its effects."""
        async with self._lock:
            effects = fn(self.clock())
            await self._apply(effects)
            return effects

    async def _apply(self, effects: list[Effect]) -> None:
        changed_cars: dict[str, None] = {}
        ride_changes: list[Ride] = []
        for effect in effects:
            match effect:
                case RideChanged(ride):
                    ride_changes.append(ride)
                case CarChanged(car_id):
                    changed_cars[car_id] = None
                case PressFloor() | HoldDoor() | ReleaseDoor():
                    queue = self._commands.get(effect.elevator_id)
                    if queue is not None:
                        queue.put_nowait(effect)
                    changed_cars[effect.elevator_id] = None
        self._unsaved.update((ride.id, ride) for ride in ride_changes)  # the last of each
        await self._save()
        for ride in ride_changes:  # every change, in order, for the event stream
            self._bus.publish("ride", RideOut.of(ride).model_dump(mode="json"))
            if ride.elevator_id:
                changed_cars[ride.elevator_id] = None
        for car_id in changed_cars:
            view = car_view(self.dispatcher.cars[car_id], self.dispatcher)
            await self._store.put_car(car_id, view)
            self._bus.publish("elevator", view)

    async def _save(self) -> None:
        if not self._unsaved:
            return
        try:
            async with self._sessionmaker() as session:
                await rides.save_rides(session, list(self._unsaved.values()))
                await session.commit()
        except Exception:  # the database is down: keep them and try again at the next step
            log.exception("could not save %d rides; will retry", len(self._unsaved))
            return
        self._unsaved.clear()

    async def _load_modes(self, session: AsyncSession) -> dict[str, tuple[Mode, str | None]]:
        rows = {row.id: row for row in await session.scalars(select(ElevatorRow))}
        for spec in self.site.elevators:
            if spec.id not in rows:
                rows[spec.id] = ElevatorRow(id=spec.id, mode=Mode.normal.value)
                session.add(rows[spec.id])
        return {
            row.id: (Mode(row.mode), row.mode_reason)
            for row in rows.values()
            if row.id in self.dispatcher.cars
        }

    # ------------------------------------------------------------------ background

    async def _ticker(self) -> None:
        period = self.settings.scheduler.tick_s
        while True:
            await asyncio.sleep(period)
            try:
                await self.step(lambda now: self.dispatcher.tick(now=now))
            except Exception:  # keep the clock running whatever one tick did
                log.exception("tick failed")

    async def _watch(self, car_id: str, adapter: ElevatorAdapter) -> None:
        """Feed the adapter's health and feedback into the dispatcher."""
        await self._adapter_state(car_id, adapter.state)
        async for state in adapter.changes():
            await self._adapter_state(car_id, state)

    async def _adapter_state(self, car_id: str, state: Any) -> None:
        try:
            door = DoorState(state.door.value)
        except ValueError:
            door = DoorState.unknown
        await self.step(
            lambda now: self.dispatcher.adapter_state(
                elevator_id=car_id,
                health=Health(state.health.value),
                floor=state.floor,
                door=door,
                now=now,
            )
        )

    async def _run_commands(self, car_id: str, adapter: ElevatorAdapter) -> None:
        """Send one car's commands in the order the dispatcher gave them."""
        queue = self._commands[car_id]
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
            except AdapterError as exc:  # its health change reaches the dispatcher by _watch
                log.warning("%s: %s failed: %s", car_id, type(command).__name__, exc)
            except Exception:  # a bug in one adapter must not stop this car's commands
                log.exception("%s: %s raised", car_id, type(command).__name__)
