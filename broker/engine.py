"""The engine: the broker's use cases, around the pure dispatcher.

Routers and other transports call its use cases and reads, nothing else of the broker's live
state. Each use case runs one input through the `Dispatcher` under the engine's lock, which
guards the dispatcher's memory only; what the input changed leaves after the lock is released:
- device commands go to each car's command queue, sent in order by that car's worker;
- ride changes go to the `Outbox`, stored in order and then announced on the `EventBus`; a
  use case answers only once its change is stored (`NotStored` after `ack_timeout_s`);
- car snapshots are published at once and mirrored to the `LiveStore` by a task of their own,
  best effort (a store that fails is retried and reported, never in a request's way).

Control runs on the monotonic `Clock`; rides leave the engine in wall time (`to_wall`) and come
back from the database through `from_wall`. Background tasks (the tick, the cars' watches and
command workers, the outbox, the mirror) run under one `Supervisor`, restarted with backoff.
"""

from __future__ import annotations

import asyncio
import logging
import uuid
from collections.abc import Callable, Mapping
from datetime import timedelta
from functools import partial
from typing import TypeVar

from sqlalchemy import Table
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.bookkeeping import Stamps
from broker.config import Settings, dispatch_config
from broker.core.car import Mode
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
from broker.core.errors import IllegalTransition, RequestConflict, UnknownElevator, UnknownRide
from broker.core.inputs import Health, Observation, Progress
from broker.core.planner import Stop
from broker.core.ride import Ride, RideState, shift_times
from broker.db import utcnow
from broker.elevators.service import load_modes
from broker.events import EventBus
from broker.live import LiveStore
from broker.outbox import Fence, NotStored, Outbox
from broker.rides import service as rides
from broker.rides.requests import StoredRequests
from broker.robots.models import RobotRow
from broker.snapshots import CarSnapshot, car_snapshot
from broker.workers import LiveMirror, ModelSaver, send_commands
from elevator_adapters.base import DeviceState, ElevatorAdapter
from fleet_tasks import Clock, Supervisor
from site_model import Site

log = logging.getLogger(__name__)

T = TypeVar("T")
_IN_CAR = tuple(s for s in RideState if s.robot_in_car)
BEAT_EVERY = timedelta(seconds=30)  # a robot's last heartbeat in the database
Input = Callable[[float], tuple[T, list[Effect]]]


class Engine:
    def __init__(
        self,
        *,
        site: Site,
        settings: Settings,
        sessionmaker: async_sessionmaker[AsyncSession],
        bus: EventBus,
        readers: async_sessionmaker[AsyncSession] | None = None,
        store: LiveStore,
        adapters: Mapping[str, ElevatorAdapter],
        clock: Clock,
        fence: Fence | None = None,  # `Outbox`'s
    ) -> None:
        self.site = site
        self.settings = settings
        self.clock = clock
        self.dispatcher = Dispatcher(
            site, dispatch_config(settings), new_id=lambda: str(uuid.uuid4())
        )
        self._sessionmaker = sessionmaker
        self._readers = readers or sessionmaker  # lookups that write nothing
        self._requests = StoredRequests(self._readers)  # ended rides' requests
        self._bus = bus
        self._store = store
        self._adapters = dict(adapters)
        self._adapter_types = {spec.id: spec.adapter.type for spec in site.elevators}
        self._lock = asyncio.Lock()
        self.outbox = Outbox(sessionmaker, on_stored=partial(bus.publish, "ride"), fence=fence)
        self.supervisor = Supervisor()
        self._commands: dict[str, asyncio.Queue[DeviceCommand]] = {
            car_id: asyncio.Queue() for car_id in self._adapters
        }
        self._mirror = LiveMirror(store)
        self._models = ModelSaver(sessionmaker, clock)  # the cars' learnt models (issue 8)
        robots: Table = RobotRow.__table__  # type: ignore[assignment]
        # each robot's last heartbeat, bookkeeping (the lease is in memory): written in batches
        self.heartbeats = Stamps(robots, "last_heartbeat_at", sessionmaker, resolution=BEAT_EVERY)
        self.started = False

    # ------------------------------------------------------------------ life

    async def start(self) -> None:
        async with self._sessionmaker() as session:
            modes = await load_modes(session, list(self.dispatcher.cars))
            stored = await rides.active_rides(session)
            active = [self._from_wall(r) for r in stored]
            await self._requests.fill(session)
            await session.commit()
        self.outbox.remember(stored)
        await self._models.load(list(self.dispatcher.cars))

        def restore(now: float) -> tuple[None, list[Effect]]:
            self._models.restore(self.dispatcher, now=now)  # before the rides
            effects: list[Effect] = []
            for elevator_id, (mode, reason) in modes.items():
                if mode is not Mode.normal:
                    effects += self.dispatcher.set_mode(
                        elevator_id=elevator_id, mode=mode, reason=reason or "",
                        actor="restore", now=now,
                    )  # fmt: skip
            effects += self.dispatcher.restore(active, now=now)
            return None, [*effects, *(CarChanged(c) for c in self.dispatcher.cars)]

        await self._step(restore)
        spawn = self.supervisor.spawn
        spawn("outbox", self.outbox.run)
        spawn("live-store", self._mirror.run)
        spawn("ticker", self._ticker)
        spawn("car-models", self._models.run)
        spawn("heartbeats", self.heartbeats.run)
        for car_id, adapter in self._adapters.items():
            adapter.start()
            spawn(f"watch-{car_id}", partial(self._watch, car_id, adapter))
            commands = partial(send_commands, car_id, self._commands[car_id], adapter)
            spawn(f"commands-{car_id}", commands)
        self.started = True
        log.info("engine started: %d cars, %d rides resumed", len(self._adapters), len(active))

    async def stop(self, *, flush: bool = True) -> None:
        """Stop driving the cars; then store what is pending, unless a replica steps down."""
        await self.supervisor.aclose()
        for adapter in self._adapters.values():
            await adapter.aclose()
        self.started = False
        if flush:  # bounded, so that a broker stops even with its database down
            await self.outbox.drain(within_s=self.settings.database.ack_timeout_s)
        for pending in (self._models, self.heartbeats) if flush else ():
            await pending.flush()
        await self.outbox.aclose()

    # ------------------------------------------------------------------ use cases

    async def request_ride(
        self, *, robot_id: str, client_request_id: str, origin: str, destination: str,
        footprint_m2: float, priority: int, at_hall: bool,
    ) -> tuple[Ride, bool]:  # fmt: skip
        """The ride of this request, and whether this call created it. A request re-sent with
        the same client request id gets the same ride, live or ended (a re-send saying
        `at_hall` now tells the broker the robot is at the hall)."""
        if self.dispatcher.live_request(robot_id, client_request_id) is None:
            ended = await self._requests.get((robot_id, client_request_id))
            if ended is not None and ended.terminal:
                if (ended.origin, ended.destination) != (origin, destination):
                    raise RequestConflict(client_request_id)
                return ended, False

        def request(now: float) -> tuple[tuple[str, bool], list[Effect]]:
            self._requests.taking((robot_id, client_request_id))  # before its ride can end
            existing = self.dispatcher.live_request(robot_id, client_request_id)
            if existing is not None and at_hall and not existing.robot_at_hall:
                if (existing.origin, existing.destination) != (origin, destination):
                    raise RequestConflict(client_request_id)
                effects = self.dispatcher.progress(
                    ride_id=existing.id, robot_id=robot_id, progress=Progress.at_hall, now=now
                )
                return (existing.id, False), effects
            ride, effects = self.dispatcher.request(
                robot_id=robot_id, client_request_id=client_request_id, origin=origin,
                destination=destination, footprint_m2=footprint_m2, priority=priority,
                at_hall=at_hall, now=now,
            )  # fmt: skip
            return (ride.id, existing is None), effects

        (ride_id, created), changed = await self._durable_step(request)
        return self._latest(ride_id, changed), created

    async def progress(self, *, ride_id: str, robot_id: str, progress: Progress) -> Ride:
        """A robot's report of its own progress; re-sending `exited` on the completed ride
        answers the ride again."""
        ended = await self._ended(ride_id, action=progress, resend=progress is Progress.exited)
        if ended is not None:
            return ended
        changed = await self._durable(
            lambda now: self.dispatcher.progress(
                ride_id=ride_id, robot_id=robot_id, progress=progress, now=now
            )
        )
        return self._latest(ride_id, changed)

    async def observe(
        self, *, ride_id: str, robot_id: str, observation: Observation, value: float | None
    ) -> Ride:
        await self._ended(ride_id, action=observation)
        changed = await self._durable(
            lambda now: self.dispatcher.observe(
                ride_id=ride_id, robot_id=robot_id, observation=observation, value=value, now=now
            )
        )
        return self._latest(ride_id, changed)

    async def cancel(self, *, ride_id: str, actor: str, reason: str) -> Ride:
        await self._ended(ride_id, action="cancel")
        changed = await self._durable(
            lambda now: self.dispatcher.cancel(ride_id=ride_id, actor=actor, now=now, reason=reason)
        )
        return self._latest(ride_id, changed)

    async def heartbeat(self, *, robot_id: str) -> float:
        """Renew the robot's lease; returns when it expires (Unix time)."""
        await self._durable(lambda now: self.dispatcher.heartbeat(robot_id=robot_id, now=now))
        self.heartbeats.note(robot_id, utcnow())
        lease = self.dispatcher.leases[robot_id]
        return self.clock.to_wall(lease)

    async def set_mode(
        self, *, elevator_id: str, mode: Mode, reason: str, actor: str
    ) -> CarSnapshot:
        await self._durable(
            lambda now: self.dispatcher.set_mode(
                elevator_id=elevator_id, mode=mode, reason=reason, actor=actor, now=now
            )
        )
        return self.car(elevator_id)

    async def release_holds(self, *, elevator_id: str, actor: str) -> tuple[list[str], CarSnapshot]:
        """An operator ends every door hold at the car's stop: whose holds ended, the car."""
        release = partial(self.dispatcher.release_holds, elevator_id=elevator_id, actor=actor)
        released, _ = await self._durable_step(lambda now: release(now=now))
        return released, self.car(elevator_id)

    # ------------------------------------------------------------------ reads

    async def ride(self, ride_id: str) -> Ride | None:
        """The ride, live or ended (read from the database), in wall time."""
        live = self.dispatcher.rides.get(ride_id)
        if live is not None:
            return self._to_wall(live)
        async with self._readers() as session:
            return await rides.get_ride(session, ride_id)

    def car(self, elevator_id: str) -> CarSnapshot:
        try:
            return self._mirror.latest[elevator_id]
        except KeyError:
            raise UnknownElevator(elevator_id) from None

    def cars(self) -> list[CarSnapshot]:
        return [self._mirror.latest[c] for c in sorted(self._mirror.latest)]

    def queue(self, elevator_id: str) -> tuple[list[Stop], list[Ride], list[Ride]]:
        """The car's stop plan, its rides in plan order, and the rides waiting for a car that
        it could serve (in the order they will be considered)."""
        plan = self.dispatcher.queue(elevator_id)
        car = self.dispatcher.cars[elevator_id]
        live = self.dispatcher.rides
        ordered = dict.fromkeys(r for s in plan for r in (*s.pickups, *s.dropoffs) if r in live)
        waiting = self.dispatcher.waiting(now=self.clock.now())
        return (
            plan,
            [self._to_wall(live[r]) for r in ordered],
            [self._to_wall(r) for r in waiting if car.serves(r.origin, r.destination)],
        )

    def robot(self, robot_id: str) -> tuple[float | None, Ride | None]:
        """When the robot's lease expires (Unix time, None without one) and its live ride."""
        lease = self.dispatcher.leases.get(robot_id)
        ride = next(iter(self.dispatcher.rides.of_robot(robot_id)), None)
        return (
            None if lease is None else self.clock.to_wall(lease),
            None if ride is None else self._to_wall(ride),
        )

    # ------------------------------------------------------------------ steps

    async def _step(self, fn: Input[T]) -> tuple[T, list[Ride], asyncio.Future[None]]:
        """Run one input through the dispatcher under the lock; then carry out its effects.
        Returns its value, the rides it changed (wall time) and the outbox's receipt."""
        async with self._lock:
            value, effects = fn(self.clock.now())
            changed: list[Ride] = []
            cars: dict[str, None] = {}
            for effect in effects:
                match effect:
                    case RideChanged(ride):
                        changed.append(self._to_wall(ride))
                        if ride.elevator_id:
                            cars[ride.elevator_id] = None
                    case CarChanged(car_id):
                        cars[car_id] = None
                    case PressFloor() | HoldDoor() | ReleaseDoor():
                        queue = self._commands.get(effect.elevator_id)
                        if queue is not None:
                            queue.put_nowait(effect)
                        cars[effect.elevator_id] = None
            self._models.note({c: self.dispatcher.cars[c] for c in cars})  # (`ModelSaver`)
            views = [self._snapshot(car_id) for car_id in cars]
            receipt = self.outbox.add(changed)
        for view in views:
            self._mirror.update(view)
            self._bus.publish("elevator", view)
        return value, changed, receipt

    async def _durable_step(self, fn: Input[T]) -> tuple[T, list[Ride]]:
        """`_step`, answered once its ride changes are stored."""
        value, changed, receipt = await self._step(fn)
        if not receipt.done():  # (a heartbeat changes no ride: no timer to set)
            try:
                async with asyncio.timeout(self.settings.database.ack_timeout_s):
                    await asyncio.shield(receipt)
            except TimeoutError:
                raise NotStored(
                    "the database did not store the change in time; it is kept and will be "
                    "stored when the database answers",
                    transient=True,
                ) from None
        receipt.result()  # `NotStored` if the database refused a change
        return value, changed

    async def _durable(self, fn: Callable[[float], list[Effect]]) -> list[Ride]:
        """`_durable_step` of an input that returns only effects."""
        _, changed = await self._durable_step(lambda now: (None, fn(now)))
        return changed

    def _snapshot(self, car_id: str) -> CarSnapshot:
        car, aboard = self.dispatcher.cars[car_id], self.dispatcher.rides.in_states(*_IN_CAR)
        riders = [r.id for r in aboard if r.elevator_id == car_id]
        return car_snapshot(
            car, adapter=self._adapter_types[car_id], riders=riders, to_wall=self.clock.to_wall
        )

    def _latest(self, ride_id: str, changed: list[Ride]) -> Ride:
        """The ride as it stands after a step: live, or its last change (it just ended)."""
        last = next((r for r in reversed(changed) if r.id == ride_id), None)
        if last is not None:  # its last change is how it stands (in wall time already)
            return last
        live = self.dispatcher.rides.get(ride_id)
        if live is None:
            raise UnknownRide(ride_id)
        return self._to_wall(live)

    async def _ended(self, ride_id: str, *, action: str, resend: bool = False) -> Ride | None:
        """None for a live ride. An ended one answers 409 with its state, or is returned when
        the action re-sends what ended it (`resend`: `exited` on a completed ride)."""
        if ride_id in self.dispatcher.rides:
            return None
        ride = await self.ride(ride_id)
        if ride is None:
            raise UnknownRide(ride_id)
        if resend and ride.state is RideState.completed:
            return ride
        raise IllegalTransition(ride_id=ride.id, state=ride.state, event=action)

    def _to_wall(self, ride: Ride) -> Ride:
        return shift_times(ride, self.clock.to_wall)

    def _from_wall(self, ride: Ride) -> Ride:
        return shift_times(ride, self.clock.from_wall)

    # ------------------------------------------------------------------ background

    async def _ticker(self) -> None:
        while True:
            await self.clock.sleep(self.settings.dispatch.tick_s)
            await self._step(lambda now: (None, self.dispatcher.tick(now=now)))

    async def _watch(self, car_id: str, adapter: ElevatorAdapter) -> None:
        """Feed the adapter's health and feedback into the dispatcher."""
        await self._adapter_state(car_id, adapter.state)
        async for state in adapter.changes():
            await self._adapter_state(car_id, state)

    async def _adapter_state(self, car_id: str, state: DeviceState) -> None:
        door, floor, health = state.door, state.floor, Health(state.health.value)
        await self._step(
            lambda now: (
                None,
                self.dispatcher.adapter_state(
                    elevator_id=car_id, health=health, floor=floor, door=door, now=now
                ),
            )
        )
