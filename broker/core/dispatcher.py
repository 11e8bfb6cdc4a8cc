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
   is held and the robot told to enter (`board`).
4. The robot reports `entered`: its hold is released, and once everybody at the stop is done the
   next stop is pressed and the door released (`depart`).
5. Robots inside report the door closing and opening again; the floor estimator decides. Only a
   stop verified as the ride's target makes it `arrive` (door held, robot told to leave);
   any other stop is `stay_in_car`, and the target is pressed again when the door closes.
6. The robot reports `exited` (`complete`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from enum import StrEnum

from broker.core.car import (
    Car,
    CarChanged,
    DoorState,
    Effect,
    HoldDoor,
    Mode,
    Phase,
    PressFloor,
    ReleaseDoor,
    RideChanged,
    build_car,
)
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
from broker.core.floors import Displacement, Feedback, Sighting, arrived
from broker.core.holds import HoldCaps
from broker.core.planner import Load, Stop, fits, insert_ride, remove_ride
from broker.core.ride import Ride, RideEvent, RideState, advance, can, new_ride
from site_model import Site

BROKER = "broker"


class Progress(StrEnum):
    at_hall = "at_hall"  # facing the car's door on the origin floor (WP-E1)
    entered = "entered"  # inside the car (WP-E1I)
    exited = "exited"  # out of the car on the target floor (WP-E1)
    crowded = "crowded"  # the car that came is full (people, another robot): not boarding


class Observation(StrEnum):
    door_opening = "door_opening"
    door_open = "door_open"
    door_closed = "door_closed"
    displacement = "displacement"  # vertical metres since the door closed (barometer, IMU)


@dataclass(frozen=True, slots=True)
class DispatchConfig:
    policy: str = "shared"  # or "fcfs_exclusive"
    holds: HoldCaps = field(default_factory=HoldCaps)
    lease_ttl_s: float = 10.0
    ageing_per_s: float = 0.05
    max_delay_s: float = 90.0
    queue_timeout_s: float = 600.0
    call_timeout_s: float = 240.0
    arrival_confidence: float = 0.99
    repress_s: float = 10.0  # press the awaited floor again while the car has not come
    crowded_avoid_s: float = 60.0  # a ride that found a car crowded is not given it again soon
    transfer_s: float = 8.0


class Dispatcher:
    def __init__(self, site: Site, config: DispatchConfig, *, new_id: Callable[[], str]) -> None:
        self.site = site
        self.config = config
        self._new_id = new_id
        self.cars: dict[str, Car] = {
            spec.id: build_car(spec, site, config.holds, transfer_s=config.transfer_s)
            for spec in site.elevators
        }
        self.rides: dict[str, Ride] = {}  # rides that are not terminal
        self._by_request: dict[tuple[str, str], str] = {}
        self.leases: dict[str, float] = {}  # robot -> lease expiry
        self._called_at: dict[str, float] = {}  # ride -> when its origin was pressed
        self._avoid: dict[str, tuple[str, float]] = {}  # ride -> (car it found crowded, until)
        self._floors = {f.name for f in site.floors}
        self._out: list[Effect] = []

    # ------------------------------------------------------------------ inputs

    def request(
        self,
        *,
        robot_id: str,
        client_request_id: str,
        origin: str,
        destination: str,
        footprint_m2: float,
        priority: int,
        at_hall: bool,
        now: float,
    ) -> tuple[Ride, list[Effect]]:
        """Ask for a ride. Sending the same client request id again returns the same ride."""
        existing = self._by_request.get((robot_id, client_request_id))
        if existing is not None:
            ride = self.rides[existing]
            if (ride.origin, ride.destination) != (origin, destination):
                raise RequestConflict(client_request_id)
            return ride, self._flush()
        for floor in (origin, destination):
            if floor not in self._floors:
                raise UnknownFloor(floor)
        if origin == destination:
            raise SameFloor(origin)
        serving = [c for c in self.cars.values() if c.serves(origin, destination)]
        if not serving:
            raise NoCarServes(origin, destination)
        if all(c.mode is Mode.fire for c in serving):
            raise NoCarInService(origin, destination)
        active = self._rides_of(robot_id)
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
        self._by_request[(robot_id, client_request_id)] = ride.id
        self.rides[ride.id] = ride
        self._emit_ride(ride)
        ride = self._event(ride, RideEvent.accept, now, cause="ride accepted")
        self.leases[robot_id] = now + self.config.lease_ttl_s
        self._assign(now)
        self._drive(now)
        return self.rides.get(ride.id, ride), self._flush()

    def heartbeat(self, *, robot_id: str, now: float) -> list[Effect]:
        """Renew the robot's lease and the door holds of its rides at a stop."""
        self.leases[robot_id] = now + self.config.lease_ttl_s
        for ride in self._rides_of(robot_id):
            self._renew_hold(ride, now)
        return self._flush()

    def cancel(self, *, ride_id: str, actor: str, now: float, reason: str) -> list[Effect]:
        ride = self._ride(ride_id)
        self._end(ride, RideEvent.cancel, now, actor=actor, cause=reason)
        self._drive(now)
        return self._flush()

    def progress(
        self, *, ride_id: str, robot_id: str, progress: Progress, now: float
    ) -> list[Effect]:
        ride = self._owned(ride_id, robot_id)
        self.leases[robot_id] = now + self.config.lease_ttl_s
        match progress:
            case Progress.at_hall:  # re-sent or late: nothing to do once past the queue
                if ride.state in (RideState.queued, RideState.requested):
                    self.rides[ride.id] = replace(ride, robot_at_hall=True)
                    self._assign(now)
            case Progress.entered:
                if ride.state is RideState.boarding:
                    car = self.cars[ride.elevator_id or ""]
                    car.holds.release(ride.id)
                    self._event(
                        ride, RideEvent.depart, now, actor=robot_id, cause="robot inside the car"
                    )
                    self._finish_stop_if_done(car, now)
                elif not ride.state.robot_in_car:
                    raise IllegalTransition(ride_id=ride.id, state=ride.state, event="entered")
            case Progress.exited:
                self._check(ride, RideEvent.complete)
                car = self.cars[ride.elevator_id or ""]
                car.holds.release(ride.id)
                if ride.diverted:
                    diverted = next(
                        t for t in reversed(ride.history) if t.event is RideEvent.divert
                    )
                    reason = f"left the car at floor {ride.target}: {diverted.cause}"
                    self._end(ride, RideEvent.fail, now, actor=robot_id, cause=reason)
                else:
                    self._end(ride, RideEvent.complete, now, actor=robot_id, cause="robot out")
                self._board_pickups(car, now)
                self._finish_stop_if_done(car, now)
            case Progress.crowded:
                if ride.state not in (RideState.car_called, RideState.boarding):
                    raise IllegalTransition(ride_id=ride.id, state=ride.state, event="crowded")
                car_id = ride.elevator_id or ""
                self._avoid[ride.id] = (car_id, now + self.config.crowded_avoid_s)
                self._unassign(ride, now, cause=f"{car_id} was crowded: waiting for another car")
                self._assign(now)
        self._drive(now)
        return self._flush()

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
        ride = self._owned(ride_id, robot_id)
        self.leases[robot_id] = now + self.config.lease_ttl_s
        car = self.cars.get(ride.elevator_id or "")
        if car is None or ride.state in (RideState.queued, RideState.assigned):
            return self._flush()
        opened = observation in (Observation.door_opening, Observation.door_open)
        if ride.state is RideState.car_called and opened:
            # a robot in the hall of its origin sees this car's door open: the car is there
            car.estimator.observe(Sighting(ride.origin))
            self._at_floor(car, ride.origin, now)
        elif ride.state is RideState.riding:
            if observation is Observation.door_closed:
                self._door_closed(car, now)
            elif opened:
                self._door_opened(car, now)
            elif observation is Observation.displacement and value is not None:
                car.estimator.observe(Displacement(value))
        self._drive(now)
        return self._flush()

    def adapter_state(
        self,
        *,
        elevator_id: str,
        health: str,
        floor: str | None,
        door: DoorState,
        now: float,
    ) -> list[Effect]:
        """What the car's adapter reports: its health, and floor and door where it can tell."""
        car = self._car(elevator_id)
        was_usable = car.usable
        car.health = health
        if floor is not None and floor in car.spec.floors:
            car.estimator.observe(Feedback(floor))
        if door is not DoorState.unknown and door is not car.door:  # only cars with feedback
            car.door = door
            if door is DoorState.closed:
                self._door_closed(car, now)
            elif door in (DoorState.opening, DoorState.open) and floor is not None:
                self._at_floor(car, floor, now)
        if was_usable and not car.usable:
            self._evacuate_waiting(car, now, why=f"{car.id}'s device is {health}")
            for ride in self._riders(car):
                self._event(
                    ride,
                    RideEvent.stay_in_car,
                    now,
                    cause=f"{car.id}'s device is {health}: stay in the car until a verified stop",
                )
        self._out.append(CarChanged(car.id))
        self._assign(now)
        self._drive(now)
        return self._flush()

    def set_mode(
        self, *, elevator_id: str, mode: Mode, reason: str, actor: str, now: float
    ) -> list[Effect]:
        car = self._car(elevator_id)
        car.mode, car.mode_reason = mode, reason or None
        self._out.append(CarChanged(car.id))
        if mode is not Mode.normal:
            why = f"{car.id} is {mode}" + (f" ({reason})" if reason else "")
            self._evacuate_waiting(car, now, why=why)
            if mode in (Mode.out_of_service, Mode.fire):
                self._divert_riders(car, now, why=why)
            if mode is Mode.fire:  # no new rides start: nor do those still waiting for a car
                for ride in [r for r in self.rides.values() if r.state is RideState.queued]:
                    serving = [
                        c for c in self.cars.values() if c.serves(ride.origin, ride.destination)
                    ]
                    if all(c.mode is Mode.fire for c in serving):
                        self._end(ride, RideEvent.fail, now, cause=f"{why}: no new rides start")
        self._assign(now)
        self._drive(now)
        return self._flush()

    def tick(self, *, now: float) -> list[Effect]:
        """The clock: leases, holds, time-outs, assignment and the cars' next moves."""
        for robot_id, until in list(self.leases.items()):
            if until <= now:
                del self.leases[robot_id]
                for ride in self._rides_of(robot_id):
                    self._end(ride, RideEvent.expire, now, cause="the robot's lease expired")
        for car in self.cars.values():
            self._expire_holds(car, now)
            waiting = car.phase is Phase.travelling and car.plan and car.usable
            if waiting and now - car.pressed_at >= self.config.repress_s:
                # like Open-RMF's re-published requests: a press lost, or made while the door
                # was closing on the awaited floor, is made again
                self._press(car, car.plan[0].floor, now)
        for ride in list(self.rides.values()):
            waited = now - ride.requested_at
            if ride.state is RideState.queued and waited > self.config.queue_timeout_s:
                self._end(
                    ride,
                    RideEvent.fail,
                    now,
                    cause="no elevator could take the ride within "
                    f"{self.config.queue_timeout_s:.0f} s",
                )
            called = self._called_at.get(ride.id)
            if (
                ride.state is RideState.car_called
                and called is not None
                and now - called > self.config.call_timeout_s
            ):
                self._end(
                    ride,
                    RideEvent.fail,
                    now,
                    cause=f"{ride.elevator_id} did not come to floor {ride.origin} "
                    f"within {self.config.call_timeout_s:.0f} s",
                )
        self._assign(now)
        self._drive(now)
        return self._flush()

    def restore(self, rides: Iterable[Ride], *, now: float) -> list[Effect]:
        """Take back the rides that were not terminal when the broker stopped, safely.

        Rides waiting for a car are queued again; robots at a stop get their door hold back;
        riders keep their ride and their target is pressed again. Leases restart now.
        """
        for ride in rides:
            if ride.terminal:
                continue
            self.rides[ride.id] = ride
            self._by_request[(ride.robot_id, ride.client_request_id)] = ride.id
            self.leases[ride.robot_id] = now + self.config.lease_ttl_s
            car = self.cars.get(ride.elevator_id or "")
            if ride.state is RideState.requested:
                self._event(ride, RideEvent.accept, now, cause="restored after a broker restart")
            elif ride.state in (RideState.assigned, RideState.car_called) or car is None:
                if ride.state is not RideState.queued:
                    self._unassign(ride, now, cause="re-planned after a broker restart")
            elif ride.state is RideState.boarding:
                self._restore_at_stop(car, ride.origin, now, pickup=ride.id)
            elif ride.state in (RideState.arrived, RideState.alighting):
                self._restore_at_stop(car, ride.target or ride.destination, now, dropoff=ride.id)
            elif ride.state is RideState.riding:
                target = ride.target or ride.destination
                car.plan = self._merge(car.plan, Stop(target, (), (ride.id,)))
        self._assign(now)
        self._drive(now)
        return self._flush()

    # ------------------------------------------------------------------ views

    def queue(self, elevator_id: str) -> list[Stop]:
        return list(self._car(elevator_id).plan)

    def waiting(self, *, now: float) -> list[Ride]:
        """Rides without a car, in the order they will be considered."""
        queued = [r for r in self.rides.values() if r.state is RideState.queued]
        return sorted(queued, key=lambda r: self._rank(r, now))

    # ------------------------------------------------------------------ assignment

    def _rank(self, ride: Ride, now: float) -> tuple[float, float]:
        if self.config.policy == "fcfs_exclusive":
            return (ride.requested_at, 0.0)
        effective = ride.priority + self.config.ageing_per_s * (now - ride.requested_at)
        return (-effective, ride.requested_at)

    def _assign(self, now: float) -> None:
        """Give every waiting ride whose robot is in the hall the car that finishes it first."""
        waiting = [
            r for r in self.rides.values() if r.state is RideState.queued and r.robot_at_hall
        ]
        for ride in sorted(waiting, key=lambda r: self._rank(r, now)):
            best = None
            avoid_car, avoid_until = self._avoid.get(ride.id, ("", 0.0))
            for car in self.cars.values():
                if not (car.assignable and car.serves(ride.origin, ride.destination)):
                    continue
                if car.id == avoid_car and now < avoid_until:
                    continue
                insertion = self._insertion(car, ride, now)
                if insertion is not None and (best is None or insertion.cost_s < best[1].cost_s):
                    best = (car, insertion)
            if best is None:
                continue
            car, insertion = best
            car.plan = insertion.plan
            car.promised[ride.id] = now + insertion.completion_s
            self._event(
                ride,
                RideEvent.assign,
                now,
                cause=f"{car.id} expects to finish it in {insertion.completion_s:.0f} s",
                detail={"eta_s": round(insertion.completion_s, 1)},
                elevator_id=car.id,
            )
            if car.phase is Phase.at_stop and ride.id in car.plan[0].pickups:
                self._board_pickups(car, now)  # it joins the stop in progress

    def _insertion(self, car: Car, ride: Ride, now: float):
        aboard = {
            r.id: r.footprint_m2
            for r in self._riders(
                car, states=(RideState.riding, RideState.arrived, RideState.alighting)
            )
        }
        in_plan = {rid: self.rides[rid].footprint_m2 for rid in car.ride_ids() if rid in self.rides}
        start = car.plan[0].floor if car.phase is Phase.at_stop and car.plan else car.floor.value
        return insert_ride(
            car.profile,
            start_floor=start or car.spec.floors[0],
            plan=car.plan,
            aboard=Load(aboard if self.config.policy != "fcfs_exclusive" or aboard else {}),
            footprints={**in_plan, ride.id: ride.footprint_m2},
            ride_id=ride.id,
            origin=ride.origin,
            destination=ride.destination,
            policy=self.config.policy,
            promised={rid: t - now for rid, t in car.promised.items()},
            max_delay_s=self.config.max_delay_s,
            locked=1 if car.phase is not Phase.idle else 0,
        )

    # ------------------------------------------------------------------ driving a car

    def _drive(self, now: float) -> None:
        for car in self.cars.values():
            if car.phase is Phase.idle and car.plan and car.usable:
                self._go_to_next_stop(car, now)

    def _go_to_next_stop(self, car: Car, now: float) -> None:
        stop = car.plan[0]
        car.phase = Phase.travelling
        self._press(car, stop.floor, now)
        for ride_id in stop.pickups:
            ride = self.rides[ride_id]
            if ride.state is RideState.assigned:
                self._call(car, ride, now)
        self._out.append(CarChanged(car.id))

    def _press(self, car: Car, floor: str, now: float) -> None:
        car.asked.add(floor)
        car.pressed_at = now
        self._out.append(PressFloor(car.id, floor))

    def _call(self, car: Car, ride: Ride, now: float) -> None:
        if ride.state is RideState.assigned:
            self._called_at[ride.id] = now
            self._event(
                ride, RideEvent.call_car, now, cause=f"{car.id} called to floor {ride.origin}"
            )

    def _door_closed(self, car: Car, now: float) -> None:
        car.door = DoorState.closed
        self._out.append(CarChanged(car.id))
        estimate = car.floor
        confident = estimate.confidence >= self.config.arrival_confidence
        car.trip_closed_at, car.trip_from = now, (estimate.value if confident else None)
        car.estimator.door_closed(now)
        if car.unverified_stop and car.plan and car.usable:
            # probe: press the target again; at the target the door re-opens at once
            car.unverified_stop = False
            self._press(car, car.plan[0].floor, now)

    def _door_opened(self, car: Car, now: float) -> None:
        if car.phase is Phase.at_stop or car.door in (DoorState.opening, DoorState.open):
            return
        car.door = DoorState.opening
        self._out.append(CarChanged(car.id))
        estimate = car.estimator.door_opened(now, asked=frozenset(car.asked))
        target = car.plan[0].floor if car.plan else None
        if target is not None and arrived(
            estimate, target, threshold=self.config.arrival_confidence
        ):
            self._at_floor(car, target, now)
            return
        car.unverified_stop = True
        car.trip_closed_at, car.trip_from = (
            None,
            None,
        )  # a trip whose end is unknown teaches nothing
        for ride in self._riders(car):
            self._event(
                ride,
                RideEvent.stay_in_car,
                now,
                cause=f"stop not verified as floor {ride.target}: stay in the car",
                detail={
                    "estimate": estimate.value,
                    "confidence": round(estimate.confidence, 4),
                    "source": estimate.source,
                },
            )

    def _at_floor(self, car: Car, floor: str, now: float) -> None:
        """The car is verified at `floor` with its door opening."""
        car.door = DoorState.opening
        car.asked.discard(floor)
        if car.trip_from is not None and car.trip_closed_at is not None:
            car.estimator.learn(
                from_floor=car.trip_from, to_floor=floor, elapsed=now - car.trip_closed_at
            )
            car.profile = replace(car.profile, start_delay_s=car.estimator.start_delay_s)
        car.trip_closed_at, car.trip_from = None, None
        car.estimator.closed_at = None
        if car.phase is Phase.at_stop or not car.plan or car.plan[0].floor != floor:
            return
        car.phase = Phase.at_stop
        car.unverified_stop = False
        car.holds.begin_stop(now)
        stop = car.plan[0]
        for ride_id in stop.dropoffs:
            ride = self.rides.get(ride_id)
            if ride is not None and ride.state is RideState.riding:
                ride = self._event(ride, RideEvent.arrive, now, cause=f"verified at floor {floor}")
                self._hold(car, ride, now)
                self._event(ride, RideEvent.alight, now, cause="door held: leave the car")
        self._board_pickups(car, now)
        self._out.append(CarChanged(car.id))
        self._finish_stop_if_done(car, now)

    def _board_pickups(self, car: Car, now: float) -> None:
        """Tell the robots waiting at this stop to enter, as far as the car has room: those
        leaving here go out first."""
        if car.phase is not Phase.at_stop or not car.plan:
            return
        inside = (RideState.boarding, RideState.riding, RideState.arrived, RideState.alighting)
        aboard = {r.id: r.footprint_m2 for r in self._riders(car, states=inside)}
        for ride_id in car.plan[0].pickups:
            ride = self.rides.get(ride_id)
            if ride is None or ride.state not in (RideState.assigned, RideState.car_called):
                continue
            if fits(car.profile, {**aboard, ride.id: ride.footprint_m2}):
                self._board(car, ride, now)
                aboard[ride.id] = ride.footprint_m2

    def _board(self, car: Car, ride: Ride, now: float) -> None:
        if ride.state is RideState.assigned:
            self._call(car, ride, now)
            ride = self.rides[ride.id]
        if ride.state is RideState.car_called:
            self._hold(car, ride, now)
            self._event(
                ride,
                RideEvent.board,
                now,
                cause=f"{car.id} at floor {ride.origin}, door held: enter",
            )

    def _hold(self, car: Car, ride: Ride, now: float) -> None:
        if car.holds.request(ride.id, now) is not None and not car.door_held:
            car.door_held = True
            self._out.append(HoldDoor(car.id))

    def _renew_hold(self, ride: Ride, now: float) -> None:
        car = self.cars.get(ride.elevator_id or "")
        at_stop = ride.state in (RideState.boarding, RideState.alighting)
        if car is not None and at_stop and ride.id in car.holds.grants:
            car.holds.request(ride.id, now)

    def _expire_holds(self, car: Car, now: float) -> None:
        if car.phase is not Phase.at_stop or not car.plan:
            return
        car.holds.expire(now)
        for ride_id in car.plan[0].pickups:
            ride = self.rides.get(ride_id)
            if (
                ride is not None
                and ride.state is RideState.boarding
                and ride_id not in car.holds.grants
            ):
                self._end(
                    ride,
                    RideEvent.fail,
                    now,
                    cause="the robot did not enter before its door hold ran out",
                )
        if not car.holds.held(now):
            self._release(car)
        self._finish_stop_if_done(car, now)

    def _finish_stop_if_done(self, car: Car, now: float) -> None:
        """Leave the stop once nobody boards or leaves there any more."""
        if car.phase is not Phase.at_stop or not car.plan:
            return
        stop = car.plan[0]
        boarding = (RideState.assigned, RideState.car_called, RideState.boarding)
        leaving = (RideState.arrived, RideState.alighting)
        for ride_id in stop.pickups:
            if ride_id in self.rides and self.rides[ride_id].state in boarding:
                return
        for ride_id in stop.dropoffs:
            if ride_id in self.rides and self.rides[ride_id].state in leaving:
                return
        # everybody boarded or left: press the next stop, then let the door close (steps 7, 8)
        car.plan = car.plan[1:]
        car.holds.end_stop()
        car.phase = Phase.idle
        if car.plan and car.plan[0].floor == stop.floor and car.usable:
            # the next stop is on this floor (one ride after another): it starts at once
            car.phase = Phase.travelling
            self._at_floor(car, stop.floor, now)
            if not car.holds.held(now):
                self._release(car)
            return
        if car.plan and car.usable:
            self._go_to_next_stop(car, now)
        self._release(car)
        self._out.append(CarChanged(car.id))

    def _release(self, car: Car) -> None:
        if car.door_held:
            car.door_held = False
            self._out.append(ReleaseDoor(car.id))

    def _restore_at_stop(
        self,
        car: Car,
        floor: str,
        now: float,
        *,
        pickup: str | None = None,
        dropoff: str | None = None,
    ) -> None:
        stop = Stop(floor, (pickup,) if pickup else (), (dropoff,) if dropoff else ())
        car.plan = self._merge(car.plan, stop, front=True)
        car.phase = Phase.at_stop
        if car.holds.stop_started_at is None:
            car.holds.begin_stop(now)
        self._hold(car, self.rides[pickup or dropoff or ""], now)

    @staticmethod
    def _merge(plan: list[Stop], stop: Stop, *, front: bool = False) -> list[Stop]:
        for i, existing in enumerate(plan):
            if existing.floor == stop.floor:
                plan = list(plan)
                plan[i] = Stop(
                    stop.floor, existing.pickups + stop.pickups, existing.dropoffs + stop.dropoffs
                )
                return plan
        return [stop, *plan] if front else [*plan, stop]

    # ------------------------------------------------------------------ modes and health

    def _evacuate_waiting(self, car: Car, now: float, *, why: str) -> None:
        """Rides that have not boarded leave this car: to another car, or failed with why."""
        for ride_id in car.ride_ids():
            ride = self.rides.get(ride_id)
            if ride is None or ride.state not in (
                RideState.assigned,
                RideState.car_called,
                RideState.boarding,
            ):
                continue
            others = [
                c
                for c in self.cars.values()
                if c is not car and c.assignable and c.serves(ride.origin, ride.destination)
            ]
            if others:
                self._unassign(ride, now, cause=f"{why}: moved to another car")
            else:
                self._end(
                    ride,
                    RideEvent.fail,
                    now,
                    cause=f"{why}, and no other car in service serves floors "
                    f"{ride.origin} and {ride.destination}",
                )
        if car.phase is Phase.at_stop:
            self._finish_stop_if_done(car, now)

    def _divert_riders(self, car: Car, now: float, *, why: str) -> None:
        riders = self._riders(car)
        if not riders:
            return
        here = car.plan[0].floor if car.phase is Phase.at_stop and car.plan else None
        next_floor = here or self._next_floor(car)
        for ride in riders:
            self._event(
                ride,
                RideEvent.divert,
                now,
                cause=f"{why}: leave at floor {next_floor}",
                target=next_floor,
            )
        if here is None:
            car.plan = [Stop(next_floor, (), tuple(r.id for r in riders))]
            car.phase = Phase.idle  # the next _drive presses the floor
            car.asked.clear()
            return
        # standing at a stop: everybody gets out here, with those already leaving
        leaving = (RideState.arrived, RideState.alighting)
        staying = tuple(r for r in car.plan[0].dropoffs if self._state(r) in leaving)
        car.plan = [Stop(here, (), staying + tuple(r.id for r in riders))]
        for ride in riders:
            ride = self._event(ride, RideEvent.arrive, now, cause=f"at floor {here}")
            self._hold(car, ride, now)
            self._event(ride, RideEvent.alight, now, cause=f"{why}: leave the car here")

    def _state(self, ride_id: str) -> RideState | None:
        ride = self.rides.get(ride_id)
        return None if ride is None else ride.state

    def _next_floor(self, car: Car) -> str:
        """The nearest floor ahead of a moving car (towards its next stop)."""
        order = list(car.estimator.floors)
        here = car.floor.value or order[0]
        if not car.plan:
            return here
        i, k = order.index(here), order.index(car.plan[0].floor)
        if i == k:
            return here
        return order[i + (1 if k > i else -1)]

    # ------------------------------------------------------------------ ride bookkeeping

    def _event(
        self,
        ride: Ride,
        event: RideEvent,
        now: float,
        *,
        cause: str,
        actor: str = BROKER,
        detail=None,
        **changes,
    ) -> Ride:
        ride = advance(
            self.rides.get(ride.id, ride),
            event,
            at=now,
            actor=actor,
            cause=cause,
            detail=detail,
            **changes,
        )
        self.rides[ride.id] = ride
        self._emit_ride(ride)
        return ride

    def _emit_ride(self, ride: Ride) -> None:
        self._out.append(RideChanged(ride))

    def _end(
        self, ride: Ride, event: RideEvent, now: float, *, cause: str, actor: str = BROKER
    ) -> None:
        ride = self._event(ride, event, now, cause=cause, actor=actor)
        self._forget(ride)

    def _forget(self, ride: Ride) -> None:
        self.rides.pop(ride.id, None)
        self._by_request.pop((ride.robot_id, ride.client_request_id), None)
        self._called_at.pop(ride.id, None)
        self._avoid.pop(ride.id, None)
        car = self.cars.get(ride.elevator_id or "")
        if car is not None:
            self._drop_from_car(car, ride.id, ride.history[-1].at)

    def _unassign(self, ride: Ride, now: float, *, cause: str) -> None:
        car = self.cars.get(ride.elevator_id or "")
        self._event(ride, RideEvent.unassign, now, cause=cause, elevator_id=None)
        self._called_at.pop(ride.id, None)
        if car is not None:
            self._drop_from_car(car, ride.id, now)

    def _drop_from_car(self, car: Car, ride_id: str, now: float) -> None:
        """Take a ride out of its car's plan, holds and promises."""
        bound_for = car.plan[0].floor if car.plan else None
        car.plan = remove_ride(car.plan, ride_id, keep_first=car.phase is Phase.at_stop)
        car.promised.pop(ride_id, None)
        car.holds.release(ride_id)
        self._out.append(CarChanged(car.id))
        if car.phase is Phase.at_stop:
            if not car.holds.held(now):
                self._release(car)
            self._finish_stop_if_done(car, now)
        elif car.phase is Phase.travelling and (not car.plan or car.plan[0].floor != bound_for):
            car.phase = Phase.idle  # the next _drive presses the new first stop

    def _riders(self, car: Car, states=(RideState.riding,)) -> list[Ride]:
        return [r for r in self.rides.values() if r.elevator_id == car.id and r.state in states]

    def _rides_of(self, robot_id: str) -> list[Ride]:
        return [r for r in self.rides.values() if r.robot_id == robot_id]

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

    @staticmethod
    def _check(ride: Ride, event: RideEvent) -> None:
        if not can(ride, event):
            raise IllegalTransition(ride_id=ride.id, state=ride.state, event=event)

    def _flush(self) -> list[Effect]:
        out, self._out = self._out, []
        return out
