"""The fleet's state, and one input's work on it: the ride bookkeeping.

`Fleet` holds what the dispatcher knows between inputs: the cars, the rides that are not
terminal, the robots' leases. A `Turn` is made for each input: it carries the input's `now`
and collects the effects the input makes (its `out`), so nothing of one call is left for the
next. The modules `stops`, `assignment` and `modes` are functions of a `Turn`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from broker.core import stops
from broker.core.assignment import AssignMemo
from broker.core.car import Car, Phase
from broker.core.config import DispatchConfig
from broker.core.effects import CarChanged, Outbox, RideChanged
from broker.core.errors import IllegalTransition
from broker.core.planner import remove_ride
from broker.core.ride import Ride, RideEvent, RideState, advance, can
from broker.core.ride_table import RideTable

BROKER = "broker"


@dataclass(slots=True)
class Fleet:
    config: DispatchConfig
    cars: dict[str, Car]
    rides: RideTable = field(default_factory=RideTable)  # rides that are not terminal
    leases: dict[str, float] = field(default_factory=dict)  # robot -> lease expiry
    by_request: dict[tuple[str, str], str] = field(default_factory=dict)  # -> ride
    called_at: dict[str, float] = field(default_factory=dict)  # ride -> origin pressed at
    avoid: dict[str, tuple[str, float]] = field(default_factory=dict)  # ride -> (car, until)
    memo: AssignMemo = field(default_factory=lambda: AssignMemo())  # failed insertions


@dataclass(slots=True)
class Turn:
    """One input's work: the fleet it changes, its time, and the effects it makes."""

    fleet: Fleet
    now: float
    out: Outbox = field(default_factory=list)

    @property
    def config(self) -> DispatchConfig:
        return self.fleet.config

    @property
    def cars(self) -> dict[str, Car]:
        return self.fleet.cars

    @property
    def rides(self) -> RideTable:
        return self.fleet.rides

    def car_changed(self, car: Car) -> None:
        self.out.append(CarChanged(car.id))

    def ride_changed(self, ride: Ride) -> None:
        self.out.append(RideChanged(ride))

    # ------------------------------------------------------------------ ride bookkeeping

    def event(
        self,
        ride: Ride,
        event: RideEvent,
        *,
        cause: str,
        actor: str = BROKER,
        detail: dict[str, Any] | None = None,
        **changes: str | None,
    ) -> Ride:
        """Apply `event` to the ride as the fleet holds it now, and announce the change."""
        ride = advance(
            self.rides.get(ride.id, ride),
            event,
            at=self.now,
            actor=actor,
            cause=cause,
            detail=detail,
            **changes,
        )
        self.rides[ride.id] = ride
        self.ride_changed(ride)
        return ride

    def end(self, ride: Ride, event: RideEvent, *, cause: str, actor: str = BROKER) -> None:
        """A terminal event: the ride leaves the fleet and its car."""
        ride = self.event(ride, event, cause=cause, actor=actor)
        self.forget(ride)

    def forget(self, ride: Ride) -> None:
        fleet = self.fleet
        fleet.rides.pop(ride.id, None)
        fleet.by_request.pop((ride.robot_id, ride.client_request_id), None)
        fleet.called_at.pop(ride.id, None)
        fleet.avoid.pop(ride.id, None)
        fleet.memo.forget(ride.id)
        car = self.cars.get(ride.elevator_id or "")
        if car is not None:
            self.drop_from_car(car, ride.id)

    def unassign(self, ride: Ride, *, cause: str) -> None:
        """Back to the queue: taken off its car."""
        car = self.cars.get(ride.elevator_id or "")
        self.event(ride, RideEvent.unassign, cause=cause, elevator_id=None)
        self.fleet.called_at.pop(ride.id, None)
        if car is not None:
            self.drop_from_car(car, ride.id)

    def drop_from_car(self, car: Car, ride_id: str) -> None:
        """Take a ride out of its car's plan, holds and promises."""
        bound_for = car.plan[0].floor if car.plan else None
        car.plan = remove_ride(car.plan, ride_id, keep_first=car.phase is Phase.at_stop)
        car.delayed.pop(ride_id, None)
        car.holds.release(ride_id)
        self.car_changed(car)
        if car.phase is Phase.at_stop:
            if not car.holds.held(self.now):
                stops.release(self, car)
            stops.finish_stop_if_done(self, car)
        elif car.phase is Phase.travelling and (not car.plan or car.plan[0].floor != bound_for):
            car.phase = Phase.idle  # the next drive presses the new first stop

    # ------------------------------------------------------------------ lookups

    def riders(self, car: Car, states: tuple[RideState, ...] = (RideState.riding,)) -> list[Ride]:
        return [r for r in self.rides.in_states(*states) if r.elevator_id == car.id]

    def rides_of(self, robot_id: str) -> list[Ride]:
        return self.rides.of_robot(robot_id)

    def state(self, ride_id: str) -> RideState | None:
        ride = self.rides.get(ride_id)
        return None if ride is None else ride.state

    @staticmethod
    def check(ride: Ride, event: RideEvent) -> None:
        if not can(ride, event):
            raise IllegalTransition(ride_id=ride.id, state=ride.state, event=event)
