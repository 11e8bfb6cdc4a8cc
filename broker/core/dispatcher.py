"""The dispatcher: the fleet's rides and cars, driven by inputs, answering with effects.

Every input (a ride request, a robot's progress or observation, a heartbeat, an adapter's
report, an operator's mode change, the clock's `tick`) is a method taking `now` explicitly; it
changes the state and returns the `Effect`s for the shells to carry out: buttons to press, doors
to hold or release, rides to persist and announce. Nothing here waits, sleeps or does I/O.

How a ride goes (paper Tables 2 and 3, with a broker in the middle):
1. The robot asks for a ride and reports `at_hall` once it faces the door (WP-E1). Only rides
   whose robot waits in the hall are given a car: a car never waits for a robot that is not there.
2. The ride joins a car's stop plan (`planner.insert_ride`); when the car's next stop is its
   origin, the origin floor is pressed (`call_car`).
3. The waiting robot sees the door open: that sighting proves the car is at the origin. The door
   is held and the robot told to enter (`board`). A robot whose pick-up comes later in the plan
   may see its car stop on the way (for people): it boards then if that is sooner for the plan
   (`stops.stop_on_the_way`).
4. The robot reports `entered`: its hold is released, and once everybody at the stop is done the
   next stop is pressed and the door released (`depart`).
5. Robots inside report the door closing and opening again; the floor estimator decides. Only a
   stop verified as the ride's target makes it `arrive` (door held, robot told to leave);
   any other stop is `stay_in_car`, and the target is pressed again when the door closes.
6. The robot reports `exited` (`complete`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import replace

from broker.core import assignment, modes, stops
from broker.core.car import Car, Mode, Phase, build_car, car_spec
from broker.core.config import DispatchConfig
from broker.core.effects import Effect
from broker.core.errors import (
    IllegalTransition,
    NoCarInService,
    NoCarServes,
    NotRideOwner,
    RequestConflict,
    RobotBusy,
    SameFloor,
    UnknownElevator,
    UnknownFloor,
    UnknownRide,
)
from broker.core.fleet import Fleet, Turn
from broker.core.floors import Displacement, Feedback, Sighting
from broker.core.inputs import DoorState, Health, Observation, Progress
from broker.core.learnt import StoredModel, restore_cars
from broker.core.planner import Stop
from broker.core.ride import Ride, RideEvent, RideState, new_ride
from broker.core.ride_table import RideTable
from site_model import Site


class Dispatcher:
    def __init__(self, site: Site, config: DispatchConfig, *, new_id: Callable[[], str]) -> None:
        self.site = site
        self.config = config
        self._new_id = new_id
        cars = {
            spec.id: build_car(car_spec(spec, site), config.holds, transfer_s=config.transfer_s)
            for spec in site.elevators
        }
        self._fleet = Fleet(config=config, cars=cars)
        self._floors = frozenset(f.name for f in site.floors)

    @property
    def cars(self) -> dict[str, Car]:
        return self._fleet.cars

    @property
    def rides(self) -> RideTable:  # the rides that are not terminal
        return self._fleet.rides

    @property
    def leases(self) -> dict[str, float]:  # robot -> when its lease expires
        return self._fleet.leases

    @property
    def insertion_searches(self) -> int:
        """How many insertion searches (`planner.insert_ride`) assignment made so far."""
        return self._fleet.memo.searches

    def _turn(self, now: float) -> Turn:
        return Turn(self._fleet, now)

    # ------------------------------------------------------------------ inputs

    def request(
        self, *, robot_id: str, client_request_id: str, origin: str, destination: str,
        footprint_m2: float, priority: int, at_hall: bool, now: float,
    ) -> tuple[Ride, list[Effect]]:  # fmt: skip
        """Ask for a ride. Sending the same client request id again returns the same ride."""
        ride = self.live_request(robot_id, client_request_id)
        if ride is not None:
            if (ride.origin, ride.destination) != (origin, destination):
                raise RequestConflict(client_request_id)
            return ride, []
        if unknown := [f for f in (origin, destination) if f not in self._floors]:
            raise UnknownFloor(unknown[0])
        if origin == destination:
            raise SameFloor(origin)
        serving = [c for c in self.cars.values() if c.serves(origin, destination)]
        if not serving:
            raise NoCarServes(origin, destination)
        if all(c.mode is Mode.fire for c in serving):
            raise NoCarInService(origin, destination)
        t = self._turn(now)
        active = t.rides_of(robot_id)
        if active:
            raise RobotBusy(robot_id, active[0].id)
        ride = new_ride(
            ride_id=self._new_id(),
            robot_id=robot_id,
            client_request_id=client_request_id,
            origin=origin,
            destination=destination,
            footprint_m2=footprint_m2,
            priority=priority,
            at=now,
            robot_at_hall=at_hall,
        )
        self._fleet.by_request[(robot_id, client_request_id)] = ride.id
        self.rides[ride.id] = ride
        t.ride_changed(ride)
        ride = t.event(ride, RideEvent.accept, cause="ride accepted")
        self.leases[robot_id] = now + self.config.lease_ttl_s
        self._settle(t)
        return self.rides.get(ride.id, ride), t.out

    def heartbeat(self, *, robot_id: str, now: float) -> list[Effect]:
        """Renew the robot's lease and the door holds of its rides at a stop."""
        t = self._turn(now)
        self.leases[robot_id] = now + self.config.lease_ttl_s
        for ride in t.rides_of(robot_id):
            stops.renew_hold(t, ride)
        return t.out

    def cancel(self, *, ride_id: str, actor: str, now: float, reason: str) -> list[Effect]:
        t = self._turn(now)
        t.end(self._ride(ride_id), RideEvent.cancel, actor=actor, cause=reason)
        stops.drive(t)
        return t.out

    def progress(
        self, *, ride_id: str, robot_id: str, progress: Progress, now: float
    ) -> list[Effect]:
        t = self._turn(now)
        ride = self._owned(ride_id, robot_id)
        self.leases[robot_id] = now + self.config.lease_ttl_s
        match progress:
            case Progress.at_hall:  # re-sent or late: nothing to do once past the queue
                if ride.state in (RideState.queued, RideState.requested):
                    self.rides[ride.id] = replace(ride, robot_at_hall=True)
                    assignment.assign(t)
            case Progress.entered:
                if ride.state is RideState.boarding:
                    car = self.cars[ride.elevator_id or ""]
                    car.holds.release(ride.id)
                    t.event(ride, RideEvent.depart, actor=robot_id, cause="robot inside the car")
                    stops.finish_stop_if_done(t, car)
                elif not ride.state.robot_in_car:
                    raise IllegalTransition(ride_id=ride.id, state=ride.state, event="entered")
            case Progress.exited:
                t.check(ride, RideEvent.complete)
                car = self.cars[ride.elevator_id or ""]
                car.holds.release(ride.id)
                if ride.diverted:
                    diverted = next(
                        r for r in reversed(ride.history) if r.event is RideEvent.divert
                    )
                    reason = f"left the car at floor {ride.target}: {diverted.cause}"
                    t.end(ride, RideEvent.fail, actor=robot_id, cause=reason)
                else:
                    t.end(ride, RideEvent.complete, actor=robot_id, cause="robot out")
                stops.board_pickups(t, car)
                stops.finish_stop_if_done(t, car)
            case Progress.crowded:
                if ride.state not in (RideState.car_called, RideState.boarding):
                    raise IllegalTransition(ride_id=ride.id, state=ride.state, event="crowded")
                car_id = ride.elevator_id or ""
                self._fleet.avoid[ride.id] = (car_id, now + self.config.crowded_avoid_s)
                t.unassign(ride, cause=f"{car_id} was crowded: waiting for another car")
                assignment.assign(t)
        stops.drive(t)
        return t.out

    def observe(
        self,
        *,
        ride_id: str,
        robot_id: str,
        observation: Observation,
        now: float,
        value: float | None = None,
    ) -> list[Effect]:
        """What a robot saw of its car's door (or felt of its height) while on its ride."""
        t = self._turn(now)
        ride = self._owned(ride_id, robot_id)
        self.leases[robot_id] = now + self.config.lease_ttl_s
        car = self.cars.get(ride.elevator_id or "")
        if car is None or ride.state is RideState.queued:
            return t.out
        opened = observation in (Observation.door_opening, Observation.door_open)
        if ride.state in (RideState.assigned, RideState.car_called) and opened:
            # a robot in the hall of its origin sees this car's door open: the car is there
            car.estimator.observe(Sighting(ride.origin))
            if not stops.stop_on_the_way(t, car, ride.origin, sighted=True):
                stops.at_floor(t, car, ride.origin)
        elif ride.state is RideState.riding:
            if observation is Observation.door_closed:
                stops.door_closed(t, car)
            elif opened:
                stops.door_opened(t, car)
            elif observation is Observation.displacement and value is not None:
                car.estimator.observe(Displacement(value))
        stops.drive(t)
        return t.out

    def release_holds(
        self, *, elevator_id: str, actor: str, now: float
    ) -> tuple[list[str], list[Effect]]:
        """An operator lets the car's door go (`modes.release_holds`): whose holds ended."""
        t = self._turn(now)
        released = modes.release_holds(t, self._car(elevator_id), actor=actor)
        self._settle(t)
        return released, t.out

    def adapter_state(
        self,
        *,
        elevator_id: str,
        health: Health,
        floor: str | None,
        door: DoorState,
        now: float,
    ) -> list[Effect]:
        """What the car's adapter reports: its health, and floor and door where it can tell."""
        t = self._turn(now)
        car = self._car(elevator_id)
        was_usable = car.usable
        car.health = Health(health)
        if floor is not None and floor in car.spec.floors:
            car.estimator.observe(Feedback(floor))
        if door is not DoorState.unknown and door is not car.door:  # only cars with feedback
            car.door = door
            if door is DoorState.closed:
                stops.door_closed(t, car)
            elif door in (DoorState.opening, DoorState.open) and floor is not None:
                stops.at_floor(t, car, floor)
        if was_usable and not car.usable:
            why = f"{car.id}'s device is {car.health}"
            modes.evacuate_waiting(t, car, why=why)
            for ride in t.riders(car):
                t.event(
                    ride,
                    RideEvent.stay_in_car,
                    cause=f"{why}: stay in the car until a verified stop",
                )
        t.car_changed(car)
        self._settle(t)
        return t.out

    def set_mode(
        self, *, elevator_id: str, mode: Mode, reason: str, actor: str, now: float
    ) -> list[Effect]:
        t = self._turn(now)
        car = self._car(elevator_id)
        car.mode, car.mode_reason = mode, reason or None
        t.car_changed(car)
        if mode is not Mode.normal:
            why = f"{car.id} is {mode}" + (f" ({reason})" if reason else "")
            modes.evacuate_waiting(t, car, why=why)
            if mode in (Mode.out_of_service, Mode.fire):
                modes.divert_riders(t, car, why=why)
            if mode is Mode.fire:  # no new rides start: nor do those still waiting for a car
                for ride in [r for r in self.rides.values() if r.state is RideState.queued]:
                    serving = [
                        c for c in self.cars.values() if c.serves(ride.origin, ride.destination)
                    ]
                    if all(c.mode is Mode.fire for c in serving):
                        t.end(ride, RideEvent.fail, cause=f"{why}: no new rides start")
        self._settle(t)
        return t.out

    def tick(self, *, now: float) -> list[Effect]:
        """The clock: leases, holds, time-outs, assignment and the cars' next moves."""
        t = self._turn(now)
        for robot_id, until in list(self.leases.items()):
            if until <= now:
                del self.leases[robot_id]
                for ride in t.rides_of(robot_id):
                    t.end(ride, RideEvent.expire, cause="the robot's lease expired")
        for car in self.cars.values():
            stops.expire_holds(t, car)
            waiting = car.phase is Phase.travelling and car.plan and car.usable
            if waiting and now - car.pressed_at >= self.config.repress_s:
                # like Open-RMF's re-published requests: a press lost, or made while the door
                # was closing on the awaited floor, is made again
                stops.press(t, car, car.plan[0].floor)
        for ride in self.rides.in_states(RideState.queued, RideState.car_called):
            waited = now - ride.requested_at
            if ride.state is RideState.queued and waited > self.config.queue_timeout_s:
                t.end(
                    ride,
                    RideEvent.fail,
                    cause="no elevator could take the ride within "
                    f"{self.config.queue_timeout_s:.0f} s",
                )
            called = self._fleet.called_at.get(ride.id)
            if (
                ride.state is RideState.car_called
                and called is not None
                and now - called > self.config.call_timeout_s
            ):
                t.end(
                    ride,
                    RideEvent.fail,
                    cause=f"{ride.elevator_id} did not come to floor {ride.origin} "
                    f"within {self.config.call_timeout_s:.0f} s",
                )
        self._settle(t)
        return t.out

    def restore(self, rides: Iterable[Ride], *, now: float) -> list[Effect]:
        """Take back the rides that were not terminal when the broker stopped, safely.

        Rides waiting for a car are queued again; robots at a stop get their door hold back;
        riders keep their ride and their target is pressed again. Leases restart now.
        """
        t = self._turn(now)
        for ride in rides:
            if ride.terminal:
                continue
            self.rides[ride.id] = ride
            self._fleet.by_request[(ride.robot_id, ride.client_request_id)] = ride.id
            self.leases[ride.robot_id] = now + self.config.lease_ttl_s
            car = self.cars.get(ride.elevator_id or "")
            if ride.state is RideState.requested:
                t.event(ride, RideEvent.accept, cause="restored after a broker restart")
            elif ride.state in (RideState.assigned, RideState.car_called) or car is None:
                if ride.state is not RideState.queued:
                    t.unassign(ride, cause="re-planned after a broker restart")
            elif ride.state is RideState.boarding:
                stops.restore_at_stop(t, car, ride.origin, pickup=ride.id)
                # and where it goes once the robot is in
                car.plan = stops.merge(car.plan, Stop(ride.destination, (), (ride.id,)))
            elif ride.state in (RideState.arrived, RideState.alighting):
                stops.restore_at_stop(t, car, ride.target or ride.destination, dropoff=ride.id)
            elif ride.state is RideState.riding:
                target = ride.target or ride.destination
                car.plan = stops.merge(car.plan, Stop(target, (), (ride.id,)))
        self._settle(t)
        return t.out

    def restore_models(self, stored: Mapping[str, StoredModel], *, now: float) -> list[str]:
        """Before `restore`: take back what each car's floor estimator kept (`learnt`).
        Returns why any of it was ignored (another site, version, stale), one line each."""
        threshold = self.config.arrival_confidence
        return restore_cars(self.cars, stored, now=now, threshold=threshold)

    # ------------------------------------------------------------------ views

    def live_request(self, robot_id: str, client_request_id: str) -> Ride | None:
        ride_id = self._fleet.by_request.get((robot_id, client_request_id))
        return None if ride_id is None else self.rides.get(ride_id)

    def queue(self, elevator_id: str) -> list[Stop]:
        return list(self._car(elevator_id).plan)

    def waiting(self, *, now: float) -> list[Ride]:
        """Rides without a car, in the order they will be considered."""
        queued = self.rides.in_states(RideState.queued)
        return sorted(queued, key=lambda r: assignment.rank(self.config, r, now))

    # ------------------------------------------------------------------ helpers

    def _settle(self, t: Turn) -> None:
        """Give the waiting rides their cars, and send the idle cars to their next stops."""
        assignment.assign(t)
        stops.drive(t)

    def _ride(self, ride_id: str) -> Ride:
        try:
            return self.rides[ride_id]
        except KeyError:
            raise UnknownRide(ride_id) from None

    def _owned(self, ride_id: str, robot_id: str) -> Ride:
        ride = self._ride(ride_id)
        if ride.robot_id != robot_id:
            raise NotRideOwner(ride_id, robot_id)
        return ride

    def _car(self, elevator_id: str) -> Car:
        try:
            return self.cars[elevator_id]
        except KeyError:
            raise UnknownElevator(elevator_id) from None
