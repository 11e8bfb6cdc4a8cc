"""A pure model of one elevator car: kinematics, door cycle and full collective control.

No I/O and no clock of its own: the shell calls `Car.advance(dt)` with simulated seconds and
reads the state. Travel follows a trapezoidal speed profile (``accel_mps2`` up to
``speed_mps``, braking exactly onto the floor); the door opens, dwells and closes, re-opens
while its open button is held or someone calls at this floor, and stays open while held.

Collective control (what a real group of buttons does, and what sent the paper's robot out on
the wrong floor): a car moving in one direction stops at every floor ahead of it that has a car
call or a hall call in its direction (hall calls only while it has room), then at the farthest
call, and only then reverses. A call is registered at most once; it is cleared when the car
stops and opens for it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from site_model import DoorState

__all__ = ["Car", "CarEvent", "CarEventKind", "CarParams", "Direction", "DoorState"]

_STEP_S = 0.01  # integration step of the model, simulated seconds
_LEVEL_M = 0.01  # a car this close to a floor, and almost still, is level with it
_EPS = 1e-9


class Direction(StrEnum):
    UP = "up"
    DOWN = "down"

    @property
    def sign(self) -> int:
        return 1 if self is Direction.UP else -1

    @property
    def opposite(self) -> Direction:
        return Direction.DOWN if self is Direction.UP else Direction.UP


@dataclass(frozen=True)
class CarParams:
    floors: tuple[str, ...]  # bottom to top
    elevations: tuple[float, ...]  # metres, same order, strictly increasing
    door_open_s: float = 2.5
    door_close_s: float = 3.0
    door_dwell_s: float = 4.0
    speed_mps: float = 1.0
    accel_mps2: float = 0.8
    capacity_people: int = 8
    start_floor: int = 0

    def __post_init__(self) -> None:
        if len(self.floors) != len(self.elevations) or len(self.floors) < 2:
            raise ValueError("floors and elevations must pair up, two floors at least")
        if any(b <= a for a, b in zip(self.elevations, self.elevations[1:], strict=False)):
            raise ValueError("floor elevations must increase from the bottom floor up")


class CarEventKind(StrEnum):
    ARRIVED = "arrived"
    DOOR_OPENED = "door_opened"
    DOOR_CLOSED = "door_closed"
    DEPARTED = "departed"


@dataclass(frozen=True)
class CarEvent:
    kind: CarEventKind
    floor: str
    t: float
    direction: Direction | None


@dataclass
class Car:
    params: CarParams
    t: float = 0.0
    position_m: float = field(init=False)
    velocity_mps: float = 0.0  # signed, + is up
    direction: Direction | None = None  # committed direction (the lantern), None when idle
    door: DoorState = DoorState.closed
    door_fraction: float = 0.0
    door_held: bool = False  # the door-open button is held (by the button device)
    load: int = 0  # people inside, kept by the people model
    car_calls: set[int] = field(default_factory=set)
    hall_calls: dict[Direction, set[int]] = field(
        default_factory=lambda: {Direction.UP: set(), Direction.DOWN: set()}
    )
    alarms: int = 0
    _dwell_s: float = 0.0
    _stop: int | None = field(default=None, init=False)  # floor index it is stopped at
    _committed: int | None = field(default=None, init=False)  # the floor it is braking for
    _events: list[CarEvent] = field(default_factory=list, init=False)

    def __post_init__(self) -> None:
        self.position_m = self.params.elevations[self.params.start_floor]
        self._stop = self.params.start_floor

    # -- observation -------------------------------------------------------------------------
    @property
    def level_floor(self) -> str | None:
        """The floor the car is level with (within 1 cm, nearly still), else None."""
        if abs(self.velocity_mps) > 0.05:
            return None
        for name, z in zip(self.params.floors, self.params.elevations, strict=True):
            if abs(self.position_m - z) < _LEVEL_M:
                return name
        return None

    @property
    def moving(self) -> bool:
        return self._stop is None

    @property
    def lit_floors(self) -> frozenset[str]:
        return frozenset(self.params.floors[i] for i in self.car_calls)

    def drain_events(self) -> list[CarEvent]:
        events, self._events = self._events, []
        return events

    def index(self, floor: str) -> int:
        return self.params.floors.index(floor)  # ValueError for a floor it does not serve

    # -- buttons -----------------------------------------------------------------------------
    def press_car_call(self, floor: str) -> None:
        i = self.index(floor)
        if self._stop == i and self.door is not DoorState.closed:
            self._reopen()  # pressing the floor you are at re-opens the door
        elif self._stop == i and self.direction is None:
            self._reopen()
        else:
            self.car_calls.add(i)

    def press_hall_call(self, floor: str, direction: Direction) -> None:
        i = self.index(floor)
        if self._stop == i and self.direction in (None, direction):
            self.direction = direction
            self._reopen()
        else:
            self.hall_calls[direction].add(i)

    def set_door_hold(self, held: bool) -> None:
        if held and not self.door_held and self._stop is not None:
            self._reopen()
        if not held and self.door_held and self.door is DoorState.open:
            self._dwell_s = self.params.door_dwell_s  # released: its usual dwell, then it closes
        self.door_held = held

    def press_alarm(self) -> None:
        self.alarms += 1

    def extend_dwell(self, seconds: float) -> None:
        """People crossing the door keep it open (the door's light curtain)."""
        if self.door is DoorState.open:
            self._dwell_s = max(self._dwell_s, seconds)
        elif self.door is DoorState.closing:
            self._reopen()

    # -- time --------------------------------------------------------------------------------
    def advance(self, dt: float) -> None:
        """Let `dt` simulated seconds pass, in fixed steps so runs are reproducible."""
        while dt > _EPS:
            step = min(_STEP_S, dt)
            self._step(step)
            dt -= step

    def _step(self, dt: float) -> None:
        self.t += dt
        if self._stop is None:
            self._travel(dt)
        elif self.door is not DoorState.closed:
            self._door_step(dt)
        else:
            self._decide_at_rest()

    def _reopen(self) -> None:
        if self._stop is None:
            return
        if self.door in (DoorState.closed, DoorState.closing):
            self.door = DoorState.opening
        if self.door is DoorState.open:
            self._dwell_s = max(self._dwell_s, self.params.door_dwell_s)

    def _door_step(self, dt: float) -> None:
        p = self.params
        floor = p.floors[self._stop or 0]
        if self.door is DoorState.opening:
            self.door_fraction = min(1.0, self.door_fraction + dt / p.door_open_s)
            if self.door_fraction >= 1.0:
                self.door, self._dwell_s = DoorState.open, p.door_dwell_s
                self._events.append(
                    CarEvent(CarEventKind.DOOR_OPENED, floor, self.t, self.direction)
                )
        elif self.door is DoorState.open:
            if not self.door_held:
                self._dwell_s -= dt
                if self._dwell_s <= 0:
                    self.door = DoorState.closing
        elif self.door is DoorState.closing:
            if self.door_held:
                self.door = DoorState.opening
                return
            self.door_fraction = max(0.0, self.door_fraction - dt / p.door_close_s)
            if self.door_fraction <= 0.0:
                self.door = DoorState.closed
                self._events.append(
                    CarEvent(CarEventKind.DOOR_CLOSED, floor, self.t, self.direction)
                )

    # -- collective control ------------------------------------------------------------------
    def _calls_beyond(self, i: int, direction: Direction) -> bool:
        ahead = range(i + 1, len(self.params.floors)) if direction is Direction.UP else range(i)
        calls = self.car_calls | self.hall_calls[Direction.UP] | self.hall_calls[Direction.DOWN]
        return any(j in calls for j in ahead)

    def _any_call(self) -> bool:
        return bool(self.car_calls or any(self.hall_calls.values()))

    def _decide_at_rest(self) -> None:
        i = self._stop
        assert i is not None
        if self.door_held:
            self._reopen()
            return
        if not self._any_call():
            self.direction = None
            return
        for d in (self.direction, Direction.UP, Direction.DOWN):
            if d is not None and self._calls_beyond(i, d):
                self.direction = d
                self._stop = None
                self._events.append(
                    CarEvent(CarEventKind.DEPARTED, self.params.floors[i], self.t, d)
                )
                return
        # only calls at this very floor are left: serve them without moving
        self.car_calls.discard(i)
        for d in (Direction.UP, Direction.DOWN):
            if i in self.hall_calls[d]:
                self.hall_calls[d].discard(i)
                self.direction = d
                break
        self._reopen()

    def _wants_stop(self, i: int, d: Direction) -> bool:
        has_room = self.load < self.params.capacity_people
        if i in self.car_calls or (has_room and i in self.hall_calls[d]):
            return True
        return not self._calls_beyond(i, d)  # the farthest call, or nothing left: stop here

    def _target(self, d: Direction) -> int:
        """The first floor ahead it can still brake for and wants to stop at."""
        if self._committed is not None:
            return self._committed
        p = self.params
        v = abs(self.velocity_mps)
        braking = v * v / (2 * p.accel_mps2)
        order = range(len(p.floors)) if d is Direction.UP else range(len(p.floors) - 1, -1, -1)
        margin = max(braking - 1e-6, 1e-6)
        reachable = [i for i in order if (p.elevations[i] - self.position_m) * d.sign > margin]
        for i in reachable:
            if self._wants_stop(i, d):
                return i
        return reachable[-1] if reachable else self._nearest()

    def _nearest(self) -> int:
        z = self.params.elevations
        return min(range(len(z)), key=lambda i: abs(z[i] - self.position_m))

    def _travel(self, dt: float) -> None:
        p, d = self.params, self.direction or Direction.UP
        target = self._target(d)
        dist = (p.elevations[target] - self.position_m) * d.sign
        v = abs(self.velocity_mps)
        if self._committed is not None or dist <= v * v / (2 * p.accel_mps2) + v * dt:
            self._committed = target
            decel = v * v / (2 * dist) if dist > _EPS else p.accel_mps2
            v_new = v - decel * dt
        else:
            v_new = min(v + p.accel_mps2 * dt, p.speed_mps)
        move = (v + max(v_new, 0.0)) / 2 * dt
        if v_new <= 0 or move >= dist - 1e-6:
            self._arrive(target, d)
            return
        self.position_m += d.sign * move
        self.velocity_mps = d.sign * v_new

    def _arrive(self, i: int, d: Direction) -> None:
        self.position_m, self.velocity_mps = self.params.elevations[i], 0.0
        self._stop, self._committed = i, None
        self.car_calls.discard(i)
        new_d: Direction | None = None
        if self._calls_beyond(i, d) or i in self.hall_calls[d]:
            new_d = d
        elif i in self.hall_calls[d.opposite] or self._calls_beyond(i, d.opposite):
            new_d = d.opposite
        self.direction = new_d
        for hd in (Direction.UP, Direction.DOWN):
            if new_d in (None, hd):
                self.hall_calls[hd].discard(i)
        self._events.append(CarEvent(CarEventKind.ARRIVED, self.params.floors[i], self.t, new_d))
        self.door = DoorState.opening
