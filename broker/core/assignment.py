"""Giving waiting rides a car: their order (`rank`) and the cheapest insertion over all cars.

Only rides whose robot waits in the hall are given a car (a car never waits for a robot that
is not there). Each is offered, in rank order, to every car that may take new rides and serves
both its floors; the car whose plan grows least with it (`planner.insert_ride`) gets it.

Every input calls `assign`, so its work must not grow with the queue when nothing changed.
`AssignMemo` remembers the insertions that failed: a car's *version* changes whenever anything
its insertions depend on changes (its plan, phase, start floor, riders aboard, the delays
charged to its rides, profile), and a failed (ride, car) pair is not searched again until that
car's version moved on. This is exact: a search depends on the car's state only, not on the
time, so with the same car state it fails again and only the searches that would fail anyway
are skipped. A ride that failed on every car it may take is skipped in O(1) until some car
changes. A car's version is taken when a search of it needs it (of 100 idle cars, the few the
bound leaves), every car's only when a waiting ride was ruled out (to tell whether a car
changed since). Of the rides still worth a search, at most `DispatchConfig.assign_tries` are
searched per input, in rank order (the first always): the rest wait for the next input (the
clock ticks every 0.2 s). A ride larger than the empty car is ruled out without a search and
costs no try.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from broker.core import stops
from broker.core.car import Car, Phase
from broker.core.config import DispatchConfig, Policy
from broker.core.floors import travel_time
from broker.core.planner import (
    CarProfile,
    Insertion,
    Load,
    completion_times,
    fits,
    insert_ride,
    stop_times,
)
from broker.core.ride import Ride, RideEvent, RideState

if TYPE_CHECKING:
    from broker.core.fleet import Turn

ABOARD = (RideState.riding, RideState.arrived, RideState.alighting)
HANDOVER_GAIN_S = 10.0  # seconds sooner an idle car must finish a ride to take it over
BOUND_SLACK_S = 1e-6  # a car whose lower bound is within this of the best is still searched


def rank(config: DispatchConfig, ride: Ride, now: float) -> tuple[float, float]:
    """The order waiting rides are considered in: first come first served, or by priority
    that grows with the time waited (`ageing_per_s`)."""
    if config.policy == Policy.fcfs_exclusive:
        return (ride.requested_at, 0.0)
    effective = ride.priority + config.ageing_per_s * (now - ride.requested_at)
    return (-effective, ride.requested_at)


@dataclass(slots=True)
class AssignMemo:
    """What `assign` keeps between inputs: the cars' versions and the insertions that failed."""

    versions: dict[str, tuple[tuple[object, ...], int]] = field(default_factory=dict)
    failed: dict[str, dict[str, int]] = field(default_factory=dict)  # ride -> car -> version
    ruled_out: dict[str, int] = field(default_factory=dict)  # ride -> generation
    generation: int = 0  # moves on whenever a car's version or the assignable cars change
    assignable: frozenset[str] = frozenset()
    now: float = float("-inf")  # the latest assign's time
    searches: int = 0  # insertion searches made (`planner.insert_ride` calls), in all

    def version(self, car_id: str, key: tuple[object, ...]) -> int:
        known = self.versions.get(car_id)
        if known is not None and known[0] == key:
            return known[1]
        number = 0 if known is None else known[1] + 1
        self.versions[car_id] = (key, number)
        self.generation += 1
        return number

    def forget(self, ride_id: str) -> None:
        self.failed.pop(ride_id, None)
        self.ruled_out.pop(ride_id, None)

    def reset(self) -> None:
        """Time went back (a clock reset, a restore): start afresh."""
        self.failed.clear()
        self.ruled_out.clear()
        self.generation += 1


@dataclass(frozen=True, slots=True)
class Context:
    """One car's side of every insertion in this input, and its version."""

    start: str
    locked: int
    aboard: dict[str, float]
    in_plan: dict[str, float]
    version: int


def start_floor(car: Car) -> str:
    """Where the car's plan starts: the stop it stands at, else where it is believed to be."""
    at_stop = car.phase is Phase.at_stop and car.plan
    return (car.plan[0].floor if at_stop else car.floor.value) or car.spec.floors[0]


def lower_bound(profile: CarProfile, start: str, ride: Ride) -> float:
    """The least `insert_ride`'s cost of `ride` can be on a car whose plan starts at `start`:
    the ride's own completion time with nothing else in the way (a trip to its origin, a stop
    there, the trip on, a stop at its destination, each stop taking its door cycle and one
    robot's drive at least), and no delay to anyone. A plan's trips through other floors only
    take longer: travel time is increasing and subadditive in distance (concave, from 0)."""
    e = profile.elevations

    def trip(a: str, b: str) -> float:
        distance = e[b] - e[a]
        if not distance:
            return 0.0
        return profile.start_delay_s + travel_time(
            distance, speed=profile.speed, accel=profile.accel
        )

    stop = profile.door_cycle_s + profile.transfer_s
    return trip(start, ride.origin) + stop + trip(ride.origin, ride.destination) + stop


def car_bound(car: Car, ride: Ride) -> float:
    """`lower_bound` for this car. A car bound for a stop or standing at it (its first stop
    locked, `context`) makes that stop first in every insertion, so the ride finishes no
    sooner than `lower_bound` from that stop's floor once the stop is done; less that stop's
    door cycle when the ride is picked up there (it joins the stop). Of 100 cars with 30 busy,
    this leaves the busy cars bound for other floors out of the search."""
    start = start_floor(car)
    if car.phase is Phase.idle or not car.plan:
        return lower_bound(car.profile, start, ride)
    first = car.plan[0]
    done = stop_times(car.profile, start, car.plan[:1])[0]
    joins = car.profile.door_cycle_s if ride.origin == first.floor else 0.0
    return done + lower_bound(car.profile, first.floor, ride) - joins


def context(t: Turn, car: Car, aboard: dict[str, float]) -> Context:
    in_plan = {rid: t.rides[rid].footprint_m2 for rid in car.ride_ids() if rid in t.rides}
    start = start_floor(car)
    locked = 1 if car.phase is not Phase.idle else 0
    key = (tuple(car.plan), start, locked, aboard, in_plan, dict(car.delayed), car.profile)
    return Context(start, locked, aboard, in_plan, t.fleet.memo.version(car.id, key))


def assign(t: Turn) -> None:
    """Give every waiting ride whose robot is in the hall the car that finishes it first."""
    memo, avoid = t.fleet.memo, t.fleet.avoid
    if t.now < memo.now:
        memo.reset()
    memo.now = t.now
    if t.config.policy == Policy.shared:
        hand_over(t)
    waiting = t.rides.in_states(RideState.queued, at_hall=True)
    if not waiting:
        return
    aboard: dict[str, dict[str, float]] = {car_id: {} for car_id in t.cars}
    for r in t.rides.in_states(*ABOARD):
        if r.elevator_id in aboard:
            aboard[r.elevator_id][r.id] = r.footprint_m2
    assignable = frozenset(c.id for c in t.cars.values() if c.assignable)
    if assignable != memo.assignable:
        memo.assignable = assignable
        memo.generation += 1
    contexts: dict[str, Context] = {}

    def context_of(car: Car) -> Context:  # when a search needs it (its version moves on then)
        if car.id not in contexts:
            contexts[car.id] = context(t, car, aboard[car.id])
        return contexts[car.id]

    if any(r.id in memo.ruled_out for r in waiting):  # `settled` needs every version current
        for car_id in assignable:
            context_of(t.cars[car_id])

    def key(r: Ride) -> tuple[float, float]:
        return rank(t.config, r, t.now)

    def settled(r: Ride) -> bool:  # failed on every car it may take, none changed since
        return memo.ruled_out.get(r.id) == memo.generation and r.id not in avoid

    order = sorted((r for r in waiting if not settled(r)), key=key)
    everything = False  # `order` holds every waiting ride from here on
    tries, i = 0, 0
    while i < len(order) and tries < max(1, t.config.assign_tries):
        ride = order[i]
        i += 1
        if settled(ride):
            continue
        best: tuple[Car, Insertion] | None = None
        avoid_car, avoid_until = avoid.get(ride.id, ("", 0.0))
        failed = memo.failed.get(ride.id, {})
        tried = False
        candidates = []
        for n, car in enumerate(t.cars.values()):
            if car.id not in assignable or not car.serves(ride.origin, ride.destination):
                continue
            if car.id == avoid_car and t.now < avoid_until:
                continue
            if car.id in failed and failed[car.id] == context_of(car).version:
                continue
            candidates.append((car_bound(car, ride), n, car))
        # branch and bound: the cars by the least their insertion could cost; a car whose
        # bound exceeds the best cost found cannot win, nor can a later car of the site's
        # order whose bound equals it (ties go to the earlier car). The choice is the one
        # searching every car makes (up to costs within BOUND_SLACK_S), with fewer searches:
        # of 100 idle cars, the nearest
        candidates.sort(key=lambda c: (c[0], c[1]))
        best_n = 0
        for bound, n, car in candidates:
            if best is not None:
                if bound > best[1].cost_s + BOUND_SLACK_S:
                    break
                if bound > best[1].cost_s - BOUND_SLACK_S and n > best_n:
                    continue
            ctx, found = context_of(car), None
            room = len(ctx.in_plan) < t.config.max_plan_rides  # the planning horizon
            if room and fits(car.profile, {ride.id: ride.footprint_m2}):  # else no plan can
                tried = True
                found = _insert(t, car, ride, ctx)
            if found is None:
                memo.failed.setdefault(ride.id, failed)[car.id] = ctx.version
            elif best is None or (found.cost_s, n) < (best[1].cost_s, best_n):
                best, best_n = (car, found), n
        tries += tried
        if best is None:
            memo.ruled_out[ride.id] = memo.generation
            continue
        car, found = best
        memo.forget(ride.id)
        give(t, car, ride, found)
        contexts[car.id] = context(t, car, aboard[car.id])
        if not everything:  # rides skipped above may fit the changed car: consider them all
            everything = True
            rest = sorted(waiting, key=key)
            order, i = rest[next(k for k, r in enumerate(rest) if r is ride) + 1 :], 0


def hand_over(t: Turn) -> None:
    """A car fell idle with nothing planned: it takes the ride, among those another car has not
    been called for yet, that it finishes soonest before its car would, by `HANDOVER_GAIN_S` at
    least (the estimates do not know the people on the way). `shared` only: Open-RMF's
    first-come-first-served lift queues keep their rides."""
    cars = t.cars

    def not_called() -> list[tuple[Ride, Car]]:  # assigned: their car was not sent for them
        rides = t.rides.in_states(RideState.assigned)
        return [(r, cars[r.elevator_id]) for r in rides if r.elevator_id in cars]

    called = not_called()
    for car in cars.values():
        if not called:
            return
        if car.plan or car.phase is not Phase.idle or not car.assignable:
            continue
        best: tuple[float, Ride, Insertion] | None = None
        for ride, other in called:
            if other is car or not car.serves(ride.origin, ride.destination):
                continue
            found = insertion(t, car, ride)
            if found is None:
                continue
            there = completion_times(other.profile, start_floor(other), other.plan)
            gain = there.get(ride.id, 0.0) - found.completion_s
            if gain >= HANDOVER_GAIN_S and (best is None or gain > best[0]):
                best = (gain, ride, found)
        if best is not None:
            _, ride, found = best
            t.unassign(ride, cause=f"{car.id} is free: it finishes the ride sooner")
            t.fleet.memo.forget(ride.id)
            give(t, car, t.rides[ride.id], found)
            called = not_called()


def give(t: Turn, car: Car, ride: Ride, found: Insertion) -> None:
    car.charge(found.delays)
    car.plan = found.plan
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
    return _insert(t, car, ride, context(t, car, aboard))


def _insert(t: Turn, car: Car, ride: Ride, ctx: Context) -> Insertion | None:
    t.fleet.memo.searches += 1
    return insert_ride(
        car.profile,
        start_floor=ctx.start,
        plan=car.plan,
        aboard=Load(ctx.aboard),
        footprints={**ctx.in_plan, ride.id: ride.footprint_m2},
        ride_id=ride.id,
        origin=ride.origin,
        destination=ride.destination,
        policy=t.config.policy,
        delayed=car.delayed,
        max_delay_s=t.config.max_delay_s,
        locked=ctx.locked,
    )
