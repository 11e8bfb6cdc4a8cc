"""Driving a car through its stops: presses, the door protocol, holds, boarding and leaving.

A car's plan is served stop by stop (paper Tables 2 and 3): the broker presses the next stop's
floor (`go_to_next_stop`); a stop starts once the car is verified there (`at_floor`: a robot in
the hall saw the door open, or the estimator is sure at the target), the door is held while
robots board or leave (`hold`, `board_pickups`), and the stop ends once everybody is done
(`finish_stop_if_done`): the next stop is pressed and the door released. A stop the estimator
cannot verify keeps the riders in the car (`door_opened`) and is probed when the door closes.
A car verified at a floor its plan comes back to later (people called it there) makes its stop
there now when that finishes the plan sooner (`stop_on_the_way`, `shared` only): the robots
waiting there board, those riding there leave.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

from broker.core.car import Car, Phase
from broker.core.config import Policy
from broker.core.effects import HoldDoor, PressFloor, ReleaseDoor
from broker.core.floors import arrived
from broker.core.inputs import DoorState
from broker.core.planner import Load, Stop, fits, stop_here
from broker.core.ride import Ride, RideEvent, RideState

if TYPE_CHECKING:
    from broker.core.fleet import Turn

INSIDE = (RideState.boarding, RideState.riding, RideState.arrived, RideState.alighting)
LEAVING = (RideState.arrived, RideState.alighting)


def drive(t: Turn) -> None:
    """Send every idle car with a plan and a device that answers to its next stop."""
    for car in t.cars.values():
        if car.phase is Phase.idle and car.plan and car.usable:
            go_to_next_stop(t, car)


def go_to_next_stop(t: Turn, car: Car) -> None:
    stop = car.plan[0]
    car.phase = Phase.travelling
    press(t, car, stop.floor)
    for ride_id in stop.pickups:
        ride = t.rides[ride_id]
        if ride.state is RideState.assigned:
            call(t, car, ride)
    t.car_changed(car)


def press(t: Turn, car: Car, floor: str) -> None:
    car.asked.add(floor)
    car.pressed_at = t.now
    t.out.append(PressFloor(car.id, floor))


def call(t: Turn, car: Car, ride: Ride) -> None:
    if ride.state is RideState.assigned:
        t.fleet.called_at[ride.id] = t.now
        t.event(ride, RideEvent.call_car, cause=f"{car.id} called to floor {ride.origin}")


def door_closed(t: Turn, car: Car) -> None:
    car.door = DoorState.closed
    t.car_changed(car)
    estimate = car.floor
    confident = estimate.confidence >= t.config.arrival_confidence
    car.trip_closed_at, car.trip_from = t.now, (estimate.value if confident else None)
    car.estimator.door_closed(t.now)
    if car.unverified_stop and car.plan and car.usable:
        # probe: press the target again; at the target the door re-opens at once
        car.unverified_stop = False
        press(t, car, car.plan[0].floor)


def door_opened(t: Turn, car: Car) -> None:
    """The riders saw the door open: a stop at the target if the estimator is sure of it."""
    if car.phase is Phase.at_stop or car.door in (DoorState.opening, DoorState.open):
        return
    car.door = DoorState.opening
    t.car_changed(car)
    estimate = car.estimator.door_opened(t.now, asked=frozenset(car.asked))
    target = car.plan[0].floor if car.plan else None
    if target is not None and arrived(estimate, target, threshold=t.config.arrival_confidence):
        at_floor(t, car, target)
        return
    here = estimate.value
    if (
        here is not None
        and arrived(estimate, here, threshold=t.config.arrival_confidence)
        and stop_on_the_way(t, car, here, sighted=False)
    ):
        return
    car.unverified_stop = True
    car.trip_closed_at, car.trip_from = None, None  # a trip whose end is unknown teaches nothing
    for ride in t.riders(car):
        t.event(
            ride,
            RideEvent.stay_in_car,
            cause=f"stop not verified as floor {ride.target}: stay in the car",
            detail={
                "estimate": estimate.value,
                "confidence": round(estimate.confidence, 4),
                "source": estimate.source,
            },
        )


def at_floor(t: Turn, car: Car, floor: str) -> None:
    """The car is verified at `floor` with its door opening (the one place a car's floor
    model changes: the shell saves the models of the cars a step changed)."""
    t.car_changed(car)
    car.door = DoorState.opening
    car.asked.discard(floor)
    if car.trip_from is not None and car.trip_closed_at is not None:
        car.estimator.learn(
            from_floor=car.trip_from, to_floor=floor, elapsed=t.now - car.trip_closed_at
        )
        car.profile = replace(car.profile, start_delay_s=car.estimator.start_delay_s)
    car.estimator.verified(floor, t.now)
    car.trip_closed_at, car.trip_from = None, None
    car.estimator.closed_at = None
    if car.phase is Phase.at_stop or not car.plan or car.plan[0].floor != floor:
        return
    car.phase = Phase.at_stop
    car.unverified_stop = False
    car.holds.begin_stop(t.now)
    stop = car.plan[0]
    for ride_id in stop.dropoffs:
        ride = t.rides.get(ride_id)
        if ride is not None and ride.state is RideState.riding:
            ride = t.event(ride, RideEvent.arrive, cause=f"verified at floor {floor}")
            hold(t, car, ride)
            t.event(ride, RideEvent.alight, cause="door held: leave the car")
    board_pickups(t, car)
    t.car_changed(car)
    finish_stop_if_done(t, car)


def board_pickups(t: Turn, car: Car) -> None:
    """Tell the robots waiting at this stop to enter, as far as the car has room: those
    leaving here go out first."""
    if car.phase is not Phase.at_stop or not car.plan:
        return
    aboard = {r.id: r.footprint_m2 for r in t.riders(car, states=INSIDE)}
    for ride_id in car.plan[0].pickups:
        ride = t.rides.get(ride_id)
        if ride is None or ride.state not in (RideState.assigned, RideState.car_called):
            continue
        if fits(car.profile, {**aboard, ride.id: ride.footprint_m2}):
            board(t, car, ride)
            aboard[ride.id] = ride.footprint_m2


def board(t: Turn, car: Car, ride: Ride) -> None:
    if ride.state is RideState.assigned:
        call(t, car, ride)
        ride = t.rides[ride.id]
    if ride.state is RideState.car_called:
        hold(t, car, ride)
        t.event(ride, RideEvent.board, cause=f"{car.id} at floor {ride.origin}, door held: enter")


def hold(t: Turn, car: Car, ride: Ride) -> None:
    if car.holds.request(ride.id, t.now) is not None and not car.door_held:
        car.door_held = True
        t.out.append(HoldDoor(car.id))


def renew_hold(t: Turn, ride: Ride) -> None:
    car = t.cars.get(ride.elevator_id or "")
    at_stop = ride.state in (RideState.boarding, RideState.alighting)
    if car is not None and at_stop and ride.id in car.holds.grants:
        car.holds.request(ride.id, t.now)
        t.car_changed(car)  # the hold's new end is shown


def expire_holds(
    t: Turn,
    car: Car,
    *,
    cause: str = "the robot did not enter before its door hold ran out",
    actor: str = "broker",
) -> None:
    """Holds run out: a robot that did not enter in time loses its ride (with `cause`)."""
    if car.phase is not Phase.at_stop or not car.plan:
        return
    car.holds.expire(t.now)
    for ride_id in car.plan[0].pickups:
        ride = t.rides.get(ride_id)
        if (
            ride is not None
            and ride.state is RideState.boarding
            and ride_id not in car.holds.grants
        ):
            t.end(ride, RideEvent.fail, actor=actor, cause=cause)
    if not car.holds.held(t.now):
        release(t, car)
    finish_stop_if_done(t, car)


def finish_stop_if_done(t: Turn, car: Car) -> None:
    """Leave the stop once nobody boards or leaves there any more."""
    if car.phase is not Phase.at_stop or not car.plan:
        return
    stop = car.plan[0]
    boarding = (RideState.assigned, RideState.car_called, RideState.boarding)
    if any(t.state(ride_id) in boarding for ride_id in stop.pickups):
        return
    if any(t.state(ride_id) in LEAVING for ride_id in stop.dropoffs):
        return
    # everybody boarded or left: press the next stop, then let the door close (steps 7, 8)
    car.plan = car.plan[1:]
    car.holds.end_stop()
    car.phase = Phase.idle
    if car.plan and car.plan[0].floor == stop.floor and car.usable:
        # the next stop is on this floor (one ride after another): it starts at once
        car.phase = Phase.travelling
        at_floor(t, car, stop.floor)
        if not car.holds.held(t.now):
            release(t, car)
        return
    if car.plan and car.usable:
        go_to_next_stop(t, car)
    release(t, car)
    t.car_changed(car)


def release(t: Turn, car: Car) -> None:
    if car.door_held:
        car.door_held = False
        t.out.append(ReleaseDoor(car.id))


def restore_at_stop(
    t: Turn, car: Car, floor: str, *, pickup: str | None = None, dropoff: str | None = None
) -> None:
    """After a restart: the car stands at `floor` with the ride boarding or leaving there."""
    stop = Stop(floor, (pickup,) if pickup else (), (dropoff,) if dropoff else ())
    car.plan = merge(car.plan, stop, front=True)
    car.phase = Phase.at_stop
    if car.holds.stop_started_at is None:
        car.holds.begin_stop(t.now)
    hold(t, car, t.rides[pickup or dropoff or ""])


def merge(plan: list[Stop], stop: Stop, *, front: bool = False) -> list[Stop]:
    """`plan` with `stop` joined to its stop on the same floor, or added (first or last)."""
    for i, existing in enumerate(plan):
        if existing.floor == stop.floor:
            plan = list(plan)
            plan[i] = Stop(
                stop.floor, existing.pickups + stop.pickups, existing.dropoffs + stop.dropoffs
            )
            return plan
    return [stop, *plan] if front else [*plan, stop]


def stop_on_the_way(t: Turn, car: Car, floor: str, *, sighted: bool) -> bool:
    """The car is verified at `floor` with its door opening, though its plan goes elsewhere
    first (people called it there): those riding there leave now and, if a robot in that hall
    saw the door open (`sighted`: robots are told to enter only then, as at any stop), the
    robots waiting there board now, when that finishes the plan sooner (`planner.stop_here`).
    A car already at its stop there takes the robots its plan has for a later stop there the
    same way. Returns whether it changed the plan. `shared` only: one ride at a time is all
    `fcfs_exclusive` allows."""
    if t.config.policy != Policy.shared or not car.plan or not car.usable:
        return False
    footprints = {r: t.rides[r].footprint_m2 for r in car.ride_ids() if r in t.rides}
    aboard = {r.id: r.footprint_m2 for r in t.riders(car, states=(RideState.riding, *LEAVING))}
    current, later = None, car.plan
    if car.phase is Phase.at_stop:
        if not sighted or car.plan[0].floor != floor:
            return False
        current, later = car.plan[0], car.plan[1:]  # the load once the current stop is done:
        aboard = {r: f for r, f in aboard.items() if r not in current.dropoffs}
        aboard.update((r, footprints[r]) for r in current.pickups if r in footprints)
    elif car.plan[0].floor == floor:
        return False
    waiting = (RideState.assigned, RideState.car_called)
    here = [s for s in later if s.floor == floor]
    pickups = [r for s in here for r in s.pickups if sighted and t.state(r) in waiting]
    riding = current is None  # at its stop already, the riders' stops are left as planned
    dropoffs = [r for s in here for r in s.dropoffs if riding and t.state(r) is RideState.riding]
    found = stop_here(
        car.profile, floor=floor, plan=later, aboard=Load(aboard), footprints=footprints,
        pickups=pickups, dropoffs=dropoffs, delayed=car.delayed,
        max_delay_s=t.config.max_delay_s,
    )  # fmt: skip
    if found is None:
        return False
    plan, delays = found
    car.charge(delays)
    if current is None:
        car.plan = plan
        at_floor(t, car, floor)  # the stop begins: robots board and leave
    else:
        first = plan[0]
        joined = Stop(floor, current.pickups + first.pickups, current.dropoffs + first.dropoffs)
        car.plan = [joined, *plan[1:]]
        board_pickups(t, car)
        t.car_changed(car)
    return True
