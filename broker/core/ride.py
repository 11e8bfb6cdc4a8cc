"""The ride lifecycle: one explicit state machine, one table, one place.

    requested -> queued -> assigned -> car_called -> boarding -> riding -> arrived
              -> alighting -> completed
    terminal: completed, cancelled, failed (with a reason), expired (the robot's lease ran out)

Every change is a named event; `advance` looks the (state, event) pair up in `TRANSITIONS`,
raises `IllegalTransition` when it is not there, and appends a `Transition` recording the time,
the actor and the cause. `replay` folds a recorded history back to its state, so the history
stored in the database is always enough to know where a ride stands.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import StrEnum
from types import MappingProxyType
from typing import Any

from broker.core.errors import IllegalTransition


class RideState(StrEnum):
    requested = "requested"
    queued = "queued"
    assigned = "assigned"
    car_called = "car_called"
    boarding = "boarding"
    riding = "riding"
    arrived = "arrived"
    alighting = "alighting"
    completed = "completed"
    cancelled = "cancelled"
    failed = "failed"
    expired = "expired"

    @property
    def terminal(self) -> bool:
        return self in TERMINAL

    @property
    def robot_in_car(self) -> bool:
        """The robot is (or may be) inside the car: it must be let out, never abandoned."""
        return self in (RideState.riding, RideState.arrived, RideState.alighting)


TERMINAL = frozenset(
    {RideState.completed, RideState.cancelled, RideState.failed, RideState.expired}
)


class RideEvent(StrEnum):
    accept = "accept"  # validated and put in the queue
    assign = "assign"  # given a car and a place in its stop plan
    unassign = "unassign"  # taken off its car (car out of service, lost): back to the queue
    call_car = "call_car"  # the car's button for the origin floor was pressed
    board = "board"  # car verified at the origin, door held: the robot is told to enter
    depart = "depart"  # the robot is inside; destination pressed, its hold released
    stay_in_car = "stay_in_car"  # the car stopped on a floor not verified as the target
    divert = "divert"  # the target became the next safe floor (fire, out of service)
    arrive = "arrive"  # the car is verified at the ride's target floor
    alight = "alight"  # door held at the target: the robot is told to leave
    complete = "complete"  # the robot is out
    cancel = "cancel"
    fail = "fail"
    expire = "expire"


S, E = RideState, RideEvent
_NOT_TERMINAL = [s for s in RideState if not s.terminal]
_BEFORE_BOARDED = [S.requested, S.queued, S.assigned, S.car_called, S.boarding]

TRANSITIONS: MappingProxyType[tuple[RideState, RideEvent], RideState] = MappingProxyType(
    {
        (S.requested, E.accept): S.queued,
        (S.queued, E.assign): S.assigned,
        (S.assigned, E.call_car): S.car_called,
        (S.assigned, E.unassign): S.queued,
        (S.car_called, E.unassign): S.queued,
        (S.car_called, E.board): S.boarding,
        (S.boarding, E.unassign): S.queued,
        (S.boarding, E.depart): S.riding,
        (S.riding, E.stay_in_car): S.riding,
        (S.riding, E.divert): S.riding,
        (S.riding, E.arrive): S.arrived,
        (S.arrived, E.alight): S.alighting,
        (S.alighting, E.complete): S.completed,
        **{(s, E.cancel): S.cancelled for s in _BEFORE_BOARDED},
        **{(s, E.fail): S.failed for s in _NOT_TERMINAL},
        **{(s, E.expire): S.expired for s in _NOT_TERMINAL},
    }
)


@dataclass(frozen=True, slots=True)
class Transition:
    seq: int
    from_state: RideState | None
    to_state: RideState
    event: RideEvent | None
    at: float
    actor: str
    cause: str
    detail: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Ride:
    """A robot's request to go from `origin` to `destination`, and where it stands.

    `target` is the floor the car is taking the robot to: the destination, or the next safe
    floor once the ride is diverted. Times are seconds on the dispatcher's clock.
    """

    id: str
    robot_id: str
    client_request_id: str
    origin: str
    destination: str
    footprint_m2: float
    priority: int
    requested_at: float
    state: RideState = RideState.requested
    elevator_id: str | None = None
    target: str | None = None
    robot_at_hall: bool = False
    failure_reason: str | None = None
    history: tuple[Transition, ...] = ()

    @property
    def terminal(self) -> bool:
        return self.state.terminal

    @property
    def diverted(self) -> bool:
        return self.target is not None and self.target != self.destination


def new_ride(
    *,
    ride_id: str,
    robot_id: str,
    client_request_id: str,
    origin: str,
    destination: str,
    footprint_m2: float,
    priority: int,
    at: float,
    robot_at_hall: bool = False,
) -> Ride:
    first = Transition(0, None, RideState.requested, None, at, robot_id, "ride requested")
    return Ride(
        id=ride_id,
        robot_id=robot_id,
        client_request_id=client_request_id,
        origin=origin,
        destination=destination,
        footprint_m2=footprint_m2,
        priority=priority,
        requested_at=at,
        target=destination,
        robot_at_hall=robot_at_hall,
        history=(first,),
    )


def shift_times(ride: Ride, convert: Callable[[float], float]) -> Ride:
    """The ride with its times converted (control time <-> wall time)."""
    return replace(
        ride,
        requested_at=convert(ride.requested_at),
        history=tuple(replace(t, at=convert(t.at)) for t in ride.history),
    )


def can(ride: Ride, event: RideEvent) -> bool:
    return (ride.state, event) in TRANSITIONS


def advance(
    ride: Ride,
    event: RideEvent,
    *,
    at: float,
    actor: str,
    cause: str,
    detail: dict[str, Any] | None = None,
    **changes: Any,
) -> Ride:
    """Apply `event` to `ride`, returning the new ride; `changes` set other fields at once."""
    try:
        to_state = TRANSITIONS[(ride.state, event)]
    except KeyError:
        raise IllegalTransition(ride_id=ride.id, state=ride.state, event=event) from None
    if event is RideEvent.fail and "failure_reason" not in changes:
        changes["failure_reason"] = cause
    record = Transition(
        len(ride.history), ride.state, to_state, event, at, actor, cause, detail or {}
    )
    return replace(ride, state=to_state, history=(*ride.history, record), **changes)


def replay(history: tuple[Transition, ...] | list[Transition]) -> RideState:
    """The state a recorded history leads to; raises `IllegalTransition` if it is not valid."""
    if not history or history[0].to_state is not RideState.requested:
        raise IllegalTransition(ride_id="?", state="(none)", event="history must start requested")
    state = RideState.requested
    for record in history[1:]:
        if record.event is None or TRANSITIONS.get((state, record.event)) is not record.to_state:
            raise IllegalTransition(ride_id="?", state=state, event=str(record.event))
        state = record.to_state
    return state


class Instruction(StrEnum):
    """What the ride's robot is to do now; the robot API sends it with every ride change."""

    go_to_hall = "go_to_hall"  # drive to the car's outside waypoint and report at_hall
    wait_at_hall = "wait_at_hall"  # a car is on its way; report the door you see
    enter = "enter"  # the door is held: drive in and report entered
    stay_in_car = "stay_in_car"  # ride on; report door closed/open; do not leave
    exit = "exit"  # verified at the target, door held: drive out and report exited
    done = "done"  # the ride is over (completed)
    abort = "abort"  # the ride ended without completing (cancelled, failed, expired)


def instruction(ride: Ride) -> Instruction:
    match ride.state:
        case RideState.requested | RideState.queued:
            return Instruction.wait_at_hall if ride.robot_at_hall else Instruction.go_to_hall
        case RideState.assigned | RideState.car_called:
            return Instruction.wait_at_hall
        case RideState.boarding:
            return Instruction.enter
        case RideState.riding:
            return Instruction.stay_in_car
        case RideState.arrived | RideState.alighting:
            return Instruction.exit
        case RideState.completed:
            return Instruction.done
        case _:
            return Instruction.abort
