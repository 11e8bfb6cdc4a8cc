"""The stop plan of one car: where it will stop, who boards and who leaves at each stop.

A plan is a list of `Stop`s served in order. Riding robots are on board; each stop removes its
drop-offs and adds its pick-ups, and the load must stay within the car's capacity (robot slots
and floor area) at every point. `insert_ride` places a new ride's pick-up and drop-off where the
plan's cost grows least:

- `shared`: anywhere the ride fits, so rides going the same way share the car, as long as no
  ride already in the plan is delayed by later rides by more than `max_delay_s` in all (this
  bound is what keeps a ride from starving behind later arrivals; the delays the people's
  stops cause are not the later rides' doing and do not count against it);
- `fcfs_exclusive`: the baseline (Open-RMF's lift supervisor): one ride at a time, appended after
  everything already planned.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

from broker.core.config import Policy
from broker.core.floors import travel_time


@dataclass(frozen=True, slots=True)
class Stop:
    floor: str
    pickups: tuple[str, ...] = ()
    dropoffs: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class CarProfile:
    """What the planner knows of a car: geometry, capacity and timing."""

    elevations: Mapping[str, float]
    robots: int | None
    area_m2: float | None
    speed: float
    accel: float
    start_delay_s: float
    door_cycle_s: float  # open + dwell + close
    transfer_s: float = 8.0  # a robot driving in or out


@dataclass(frozen=True, slots=True)
class Load:
    """Robots aboard: ride id -> footprint."""

    footprints: Mapping[str, float] = field(default_factory=dict)


def fits(profile: CarProfile, footprints: Mapping[str, float]) -> bool:
    if profile.robots is not None and len(footprints) > profile.robots:
        return False
    return profile.area_m2 is None or sum(footprints.values()) <= profile.area_m2 + 1e-9


def stop_times(profile: CarProfile, start_floor: str, plan: Sequence[Stop]) -> list[float]:
    """Seconds from now until each stop of the plan is done (its door closing)."""
    times, t, here = [], 0.0, start_floor
    for stop in plan:
        distance = profile.elevations[stop.floor] - profile.elevations[here]
        if distance:
            t += profile.start_delay_s + travel_time(
                distance, speed=profile.speed, accel=profile.accel
            )
        t += profile.door_cycle_s + profile.transfer_s * (len(stop.pickups) + len(stop.dropoffs))
        times.append(t)
        here = stop.floor
    return times


def completion_times(
    profile: CarProfile, start_floor: str, plan: Sequence[Stop]
) -> dict[str, float]:
    """Seconds from now until each ride in the plan has been dropped off."""
    done: dict[str, float] = {}
    for stop, t in zip(plan, stop_times(profile, start_floor, plan), strict=True):
        for ride_id in stop.dropoffs:
            done[ride_id] = t
    return done


def feasible(
    profile: CarProfile, plan: Sequence[Stop], aboard: Load, footprints: Mapping[str, float]
) -> bool:
    """Every ride is picked up before it is dropped off and the load always fits."""
    load = dict(aboard.footprints)
    if not fits(profile, load):
        return False
    for stop in plan:
        for ride_id in stop.dropoffs:
            if ride_id not in load:
                return False
            del load[ride_id]
        for ride_id in stop.pickups:
            load[ride_id] = footprints[ride_id]
        if not fits(profile, load):
            return False
    return not load or all(any(r in s.dropoffs for s in plan) for r in load)


def _with(
    plan: list[Stop], index: int, floor: str, *, pickup: str | None, dropoff: str | None
) -> tuple[list[Stop], int]:
    """`plan` with the ride added before position `index`, merged into a neighbouring stop on
    the same floor (a car never makes two stops in a row on one floor)."""
    new = list(plan)
    add_p, add_d = ((pickup,) if pickup else ()), ((dropoff,) if dropoff else ())
    for at in (index, index - 1):
        if 0 <= at < len(new) and new[at].floor == floor:
            stop = new[at]
            new[at] = replace(stop, pickups=stop.pickups + add_p, dropoffs=stop.dropoffs + add_d)
            return new, at
    new.insert(index, Stop(floor, add_p, add_d))
    return new, index


@dataclass(frozen=True, slots=True)
class Insertion:
    plan: list[Stop]
    completion_s: float  # seconds from now until the new ride is dropped off
    cost_s: float  # completion of the new ride plus the delay it adds to the others
    delays: Mapping[str, float] = field(default_factory=dict)  # ride -> seconds it adds to it


def insert_ride(
    profile: CarProfile,
    *,
    start_floor: str,
    plan: Sequence[Stop],
    aboard: Load,
    footprints: Mapping[str, float],
    ride_id: str,
    origin: str,
    destination: str,
    policy: Policy,
    delayed: Mapping[str, float],
    max_delay_s: float,
    locked: int = 0,
) -> Insertion | None:
    """The cheapest feasible way to add a ride to a plan, or None if it cannot be added.

    `delayed` maps the rides already planned to the seconds later rides have delayed them by
    so far (`within_bound`); `locked` is how many leading stops may not be preceded by a new
    stop (the one the car is bound for or standing at), though a ride may still join them.
    """
    plan = list(plan)
    before = completion_times(profile, start_floor, plan)
    candidates: list[list[Stop]] = []
    if policy == Policy.fcfs_exclusive:
        if not plan and not aboard.footprints:
            candidates.append([Stop(origin, (ride_id,)), Stop(destination, (), (ride_id,))])
        elif plan:
            tail = [*plan, Stop(origin, (ride_id,)), Stop(destination, (), (ride_id,))]
            candidates.append(tail)
    else:
        for i in range(len(plan) + 1):
            with_pickup, at = _with(plan, i, origin, pickup=ride_id, dropoff=None)
            if at < locked and len(with_pickup) > len(plan):
                continue  # no new stop before the one the car is bound for
            for j in range(at + 1, len(with_pickup) + 1):
                candidates.append(
                    _with(with_pickup, j, destination, pickup=None, dropoff=ride_id)[0]
                )
    all_footprints = {**footprints, ride_id: footprints[ride_id]}
    best: Insertion | None = None
    for candidate in candidates:
        if policy == Policy.fcfs_exclusive:
            exclusive = all(len(s.pickups) + len(s.dropoffs) <= 1 for s in candidate)
            if not exclusive:
                continue
        if not feasible(profile, candidate, aboard, all_footprints):
            continue
        after = completion_times(profile, start_floor, candidate)
        added = added_delays(before, after)
        if policy != Policy.fcfs_exclusive and not within_bound(added, delayed, max_delay_s):
            continue
        cost = after[ride_id] + sum(added.values())  # the sum of all completion times grows
        if best is None or cost < best.cost_s:
            best = Insertion(candidate, after[ride_id], cost, added)
    return best


def remove_ride(plan: Sequence[Stop], ride_id: str, *, keep_first: bool = False) -> list[Stop]:
    """The plan without the ride; stops left empty are dropped (but the first if `keep_first`:
    the stop the car stands at ends by itself)."""
    out = []
    for i, stop in enumerate(plan):
        stop = replace(
            stop,
            pickups=tuple(r for r in stop.pickups if r != ride_id),
            dropoffs=tuple(r for r in stop.dropoffs if r != ride_id),
        )
        if stop.pickups or stop.dropoffs or (keep_first and i == 0):
            out.append(stop)
    return out


def added_delays(before: Mapping[str, float], after: Mapping[str, float]) -> dict[str, float]:
    """Seconds by which each ride of `before` finishes later in `after` (0 if not later)."""
    return {r: max(0.0, after[r] - at) for r, at in before.items() if r in after}


def within_bound(
    added: Mapping[str, float], delayed: Mapping[str, float], max_delay_s: float
) -> bool:
    """No ride a change delays (`added`) is delayed by more than `max_delay_s` in all by the
    changes made for other rides (`delayed`, what earlier changes added)."""
    return all(delayed.get(r, 0.0) + d <= max_delay_s for r, d in added.items() if d > 0.0)


def stop_here(
    profile: CarProfile,
    *,
    floor: str,
    plan: Sequence[Stop],
    aboard: Load,
    footprints: Mapping[str, float],
    pickups: Sequence[str],
    dropoffs: Sequence[str],
    delayed: Mapping[str, float],
    max_delay_s: float,
) -> tuple[list[Stop], dict[str, float]] | None:
    """The plan with a stop made now at `floor`, where the car stands though its plan goes
    elsewhere first: `pickups` board and `dropoffs` leave there instead of at their later stop
    on that floor; with the delay it adds to each ride (the door is open already: the robots'
    drives are the stop's cost). None unless the load fits, the plan's rides finish sooner in
    all (the sum of their completion times) and none is delayed past its bound
    (`within_bound`)."""
    moved = set(pickups) | set(dropoffs)
    rest: list[Stop] = []
    for stop in plan:
        if stop.floor == floor:
            stop = replace(
                stop,
                pickups=tuple(r for r in stop.pickups if r not in moved),
                dropoffs=tuple(r for r in stop.dropoffs if r not in moved),
            )
        if not (stop.pickups or stop.dropoffs):
            continue
        if rest and rest[-1].floor == stop.floor:  # never two stops in a row on one floor
            last = rest[-1]
            stop = Stop(stop.floor, last.pickups + stop.pickups, last.dropoffs + stop.dropoffs)
            rest.pop()
        rest.append(stop)
    new = [Stop(floor, tuple(pickups), tuple(dropoffs)), *rest]
    if not moved or not feasible(profile, new, aboard, footprints):
        return None
    before = completion_times(profile, floor, plan)
    # the door is open there already: the stop costs the robots' drives, not a door cycle
    after = {
        r: at - profile.door_cycle_s for r, at in completion_times(profile, floor, new).items()
    }
    added = added_delays(before, after)
    sooner = sum(after.values()) < sum(before.values())
    return (new, added) if sooner and within_bound(added, delayed, max_delay_s) else None
