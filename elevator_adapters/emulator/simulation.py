"""One car and the people who use it, advanced on a fixed grid of simulated time.

People arrive at the car's floors as a seeded Poisson process (``rate_per_min`` for the whole
car, origin and destination uniform over the served floors), press the hall button of their
direction, board when the car opens at their floor going their way (or idle) and has room,
press their destination, and leave there. Their calls are what make a car stop at intermediate
floors on a robot's ride (the paper's Tables 6-7). Pure: same seed and same commands at the
same simulated times give the same run.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field

from elevator_adapters.emulator.car import Car, CarEvent, CarEventKind, Direction, DoorState

__all__ = ["CarSimulation", "Person"]

QUANTUM_S = 0.05  # the simulation advances in whole quanta of simulated time


@dataclass
class Person:
    id: int
    origin: int
    destination: int
    arrived_t: float
    boarded_t: float | None = None

    @property
    def direction(self) -> Direction:
        return Direction.UP if self.destination > self.origin else Direction.DOWN


@dataclass
class CarSimulation:
    car: Car
    rate_per_min: float = 0.0
    seed: int = 0
    board_s: float = 1.0  # door time per person getting in or out
    max_waiting_per_floor: int = 20
    waiting: dict[int, list[Person]] = field(default_factory=dict)
    riding: list[Person] = field(default_factory=list)
    served: int = 0
    stops: list[tuple[float, str]] = field(default_factory=list)  # (t, floor) of every arrival
    _rng: random.Random = field(init=False)
    _next_arrival: float = field(init=False)
    _next_id: int = 0
    _pending_s: float = 0.0

    def __post_init__(self) -> None:
        if self.rate_per_min < 0:
            raise ValueError("rate_per_min must be >= 0")
        self._rng = random.Random(self.seed)
        self._next_arrival = self._draw_gap()

    @property
    def t(self) -> float:
        return self.car.t

    def _draw_gap(self) -> float:
        if self.rate_per_min <= 0:
            return float("inf")
        return self.car.t + self._rng.expovariate(self.rate_per_min / 60.0)

    def advance(self, dt: float) -> list[CarEvent]:
        """Let `dt` simulated seconds pass (whole quanta; the rest waits for the next call)."""
        self._pending_s += dt
        events: list[CarEvent] = []
        while self._pending_s >= QUANTUM_S - 1e-12:
            self._pending_s -= QUANTUM_S
            end = self.car.t + QUANTUM_S
            while self._next_arrival <= end:
                self._arrive()
                self._next_arrival = self._draw_gap()
            self.car.advance(end - self.car.t)
            for event in self.car.drain_events():
                self._on_event(event)
                events.append(event)
        return events

    def _arrive(self) -> None:
        n = len(self.car.params.floors)
        origin = self._rng.randrange(n)
        destination = self._rng.choice([i for i in range(n) if i != origin])
        queue = self.waiting.setdefault(origin, [])
        if len(queue) >= self.max_waiting_per_floor:
            return  # the hall is full: this person takes the stairs
        person = Person(self._next_id, origin, destination, self.car.t)
        self._next_id += 1
        queue.append(person)
        if self._can_board_now(origin, person.direction):
            self._board(origin, self.car.direction)
        else:
            self.car.press_hall_call(self.car.params.floors[origin], person.direction)

    def _can_board_now(self, i: int, direction: Direction) -> bool:
        car = self.car
        return (
            car.level_floor == car.params.floors[i]
            and car.door in (DoorState.open, DoorState.opening)
            and car.direction in (None, direction)
        )

    def _on_event(self, event: CarEvent) -> None:
        i = self.car.index(event.floor)
        if event.kind is CarEventKind.ARRIVED:
            self.stops.append((event.t, event.floor))
        elif event.kind is CarEventKind.DOOR_OPENED:
            self._alight(i)
            self._board(i, event.direction)
        elif event.kind is CarEventKind.DOOR_CLOSED:
            # whoever could not get in (full car, other direction) calls again
            for d in {p.direction for p in self.waiting.get(i, [])}:
                self.car.hall_calls[d].add(i)

    def _alight(self, i: int) -> None:
        leaving = [p for p in self.riding if p.destination == i]
        if leaving:
            self.riding = [p for p in self.riding if p.destination != i]
            self.served += len(leaving)
            self.car.load = len(self.riding)
            self.car.extend_dwell(self.board_s * len(leaving))

    def _board(self, i: int, direction: Direction | None) -> None:
        room = self.car.params.capacity_people - len(self.riding)
        queue = self.waiting.get(i, [])
        boarding = [p for p in queue if direction in (None, p.direction)][: max(room, 0)]
        if not boarding:
            return
        for person in boarding:
            queue.remove(person)
            person.boarded_t = self.car.t
            self.riding.append(person)
            self.car.press_car_call(self.car.params.floors[person.destination])
        self.car.load = len(self.riding)
        self.car.extend_dwell(self.board_s * len(boarding))
