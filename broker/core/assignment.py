"""Giving waiting rides a car: their order (`rank`) and the cheapest insertion over all cars.

Only rides whose robot waits in the hall are given a car (a car never waits for a robot that
is not there). Each is offered, in rank order, to every car that may take new rides and serves
both its floors; the car whose plan grows least with it (`planner.insert_ride`) gets it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from broker.core import stops
from broker.core.car import Car, Phase
from broker.core.config import DispatchConfig, Policy
from broker.core.planner import Insertion, Load, insert_ride
from broker.core.ride import Ride, RideEvent, RideState

if TYPE_CHECKING:
    from broker.core.fleet import Turn

ABOARD = (RideState.riding, RideState.arrived, RideState.alighting)


def rank(config: DispatchConfig, ride: Ride, now: float) -> tuple[float, float]:
    """The order waiting rides are considered in: first come first served, or by priority
    that grows with the time waited (`ageing_per_s`)."""
    if config.policy == Policy.fcfs_exclusive:
        return (ride.requested_at, 0.0)
    effective = ride.priority + config.ageing_per_s * (now - ride.requested_at)
    return (-effective, ride.requested_at)


def assign(t: Turn) -> None:
    """Give every waiting ride whose robot is in the hall the car that finishes it first."""
    waiting = [r for r in t.rides.values() if r.state is RideState.queued and r.robot_at_hall]
    for ride in sorted(waiting, key=lambda r: rank(t.config, r, t.now)):
        best: tuple[Car, Insertion] | None = None
        avoid_car, avoid_until = t.fleet.avoid.get(ride.id, ("", 0.0))
        for car in t.cars.values():
            if not (car.assignable and car.serves(ride.origin, ride.destination)):
                continue
            if car.id == avoid_car and t.now < avoid_until:
                continue
            found = insertion(t, car, ride)
            if found is not None and (best is None or found.cost_s < best[1].cost_s):
                best = (car, found)
        if best is None:
            continue
        car, found = best
        car.plan = found.plan
        car.promised[ride.id] = t.now + found.completion_s
        t.event(
            ride,
            RideEvent.assign,
            cause=f"{car.id} expects to finish it in {found.completion_s:.0f} s",
            detail={"eta_s": round(found.completion_s, 1)},
            elevator_id=car.id,
        )
        if car.phase is Phase.at_stop and ride.id in car.plan[0].pickups:
            stops.board_pickups(t, car)  # it joins the stop in progress


def insertion(t: Turn, car: Car, ride: Ride) -> Insertion | None:
    """The cheapest way to add the ride to the car's plan, or None if it does not fit."""
    aboard = {r.id: r.footprint_m2 for r in t.riders(car, states=ABOARD)}
    in_plan = {rid: t.rides[rid].footprint_m2 for rid in car.ride_ids() if rid in t.rides}
    start = car.plan[0].floor if car.phase is Phase.at_stop and car.plan else car.floor.value
    return insert_ride(
        car.profile,
        start_floor=start or car.spec.floors[0],
        plan=car.plan,
        aboard=Load(aboard),
        footprints={**in_plan, ride.id: ride.footprint_m2},
        ride_id=ride.id,
        origin=ride.origin,
        destination=ride.destination,
        policy=t.config.policy,
        promised={rid: at - t.now for rid, at in car.promised.items()},
        max_delay_s=t.config.max_delay_s,
        locked=1 if car.phase is not Phase.idle else 0,
    )
