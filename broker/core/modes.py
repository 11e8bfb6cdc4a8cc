"""A car leaving normal service (a mode set by an operator, a device that stops answering):
the rides waiting for it move to another car or fail, and its riders are let out."""

from __future__ import annotations

from typing import TYPE_CHECKING

from broker.core import stops
from broker.core.car import Car, Phase
from broker.core.planner import Stop
from broker.core.ride import RideEvent, RideState

if TYPE_CHECKING:
    from broker.core.fleet import Turn

NOT_BOARDED = (RideState.assigned, RideState.car_called, RideState.boarding)


def evacuate_waiting(t: Turn, car: Car, *, why: str) -> None:
    """Rides that have not boarded leave this car: to another car, or failed with why."""
    for ride_id in car.ride_ids():
        ride = t.rides.get(ride_id)
        if ride is None or ride.state not in NOT_BOARDED:
            continue
        others = [
            c
            for c in t.cars.values()
            if c is not car and c.assignable and c.serves(ride.origin, ride.destination)
        ]
        if others:
            t.unassign(ride, cause=f"{why}: moved to another car")
        else:
            t.end(
                ride,
                RideEvent.fail,
                cause=f"{why}, and no other car in service serves floors "
                f"{ride.origin} and {ride.destination}",
            )
    if car.phase is Phase.at_stop:
        stops.finish_stop_if_done(t, car)


def divert_riders(t: Turn, car: Car, *, why: str) -> None:
    """The riders' target becomes the next floor: where the car stands, or the nearest ahead."""
    riders = t.riders(car)
    if not riders:
        return
    here = car.plan[0].floor if car.phase is Phase.at_stop and car.plan else None
    next_floor = here or nearest_ahead(car)
    for ride in riders:
        t.event(
            ride, RideEvent.divert, cause=f"{why}: leave at floor {next_floor}", target=next_floor
        )
    if here is None:
        car.plan = [Stop(next_floor, (), tuple(r.id for r in riders))]
        car.phase = Phase.idle  # the next drive presses the floor
        car.asked.clear()
        return
    # standing at a stop: everybody gets out here, with those already leaving
    staying = tuple(r for r in car.plan[0].dropoffs if t.state(r) in stops.LEAVING)
    car.plan = [Stop(here, (), staying + tuple(r.id for r in riders))]
    for ride in riders:
        ride = t.event(ride, RideEvent.arrive, cause=f"at floor {here}")
        stops.hold(t, car, ride)
        t.event(ride, RideEvent.alight, cause=f"{why}: leave the car here")


def nearest_ahead(car: Car) -> str:
    """The nearest floor ahead of a moving car (towards its next stop)."""
    order = list(car.estimator.floors)
    here = car.floor.value or order[0]
    if not car.plan:
        return here
    i, k = order.index(here), order.index(car.plan[0].floor)
    if i == k:
        return here
    return order[i + (1 if k > i else -1)]


def release_holds(t: Turn, car: Car, *, actor: str) -> list[str]:
    """An operator lets the door go: every hold at the car's stop ends now, as if it had run
    out (a robot that has not entered loses its ride; one getting out keeps it, no longer
    held: the car waits at the stop for it). Returns the rides whose hold ended."""
    released = sorted(car.holds.grants)
    for ride_id in released:
        car.holds.grants[ride_id] = t.now
    stops.expire_holds(t, car, cause=f"{actor} released the door hold", actor=actor)
    t.car_changed(car)
    return released
