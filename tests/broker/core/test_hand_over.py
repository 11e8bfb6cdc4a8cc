"""A car fallen idle with nothing planned takes over a ride another car was not called for yet
(`assignment.hand_over`, `shared` only)."""

from __future__ import annotations

import pytest

from broker.core.inputs import DoorState, Health
from broker.core.ride import RideEvent, RideState

from .conftest import make_dispatcher, make_site


def ask(d, robot: str, origin: str, destination: str, now: float):
    ride, _ = d.request(
        robot_id=robot, client_request_id="c", origin=origin, destination=destination,
        footprint_m2=0.5, priority=0, at_hall=True, now=now,
    )  # fmt: skip
    return ride


def connect(d, car: str, health: Health, now: float):
    return d.adapter_state(
        elevator_id=car, health=health, floor=None, door=DoorState.unknown, now=now
    )


def two_rides_on_one_car(policy: str):
    """C1 is reconnecting (it takes no new ride), so both rides go to C0, one robot at a time:
    the second waits in C0's plan, its car not called for it yet."""
    d = make_dispatcher(make_site(cars=2, robots=1), policy=policy, lease_ttl_s=1e4)
    connect(d, "C1", Health.degraded, 0.5)
    first = ask(d, "a", "0", "5", 1.0)
    second = ask(d, "b", "2", "4", 2.0)
    assert [d.rides[r.id].elevator_id for r in (first, second)] == ["C0", "C0"]
    assert d.rides[first.id].state is RideState.car_called
    assert d.rides[second.id].state is RideState.assigned
    return d, first, second


def test_an_idle_car_takes_over_a_ride_it_finishes_sooner() -> None:
    d, first, second = two_rides_on_one_car("shared")
    connect(d, "C1", Health.connected, 3.0)  # C1 is free, nothing planned
    moved = d.rides[second.id]
    assert moved.elevator_id == "C1"
    assert moved.state is RideState.car_called  # C1 was sent to its origin at once
    events = [h.event for h in moved.history]
    assert events[-3:] == [RideEvent.unassign, RideEvent.assign, RideEvent.call_car]
    assert d.rides[first.id].elevator_id == "C0"  # a called ride keeps its car
    assert [s.floor for s in d.queue("C0")] == ["0", "5"]
    assert [s.floor for s in d.queue("C1")] == ["2", "4"]


@pytest.mark.parametrize("policy", ["fcfs_exclusive"])
def test_first_come_first_served_keeps_its_queues(policy: str) -> None:
    d, _, second = two_rides_on_one_car(policy)
    connect(d, "C1", Health.connected, 3.0)
    assert d.rides[second.id].elevator_id == "C0"
    assert d.rides[second.id].state is RideState.assigned


def test_no_hand_over_when_the_idle_car_is_not_sooner_by_the_margin() -> None:
    """C1 stands verified at the top floor; C0 picks the second ride up where it drops the first
    one: C1 would finish it less than 10 s sooner (about 72 s against 73 s), so it stays."""
    d = make_dispatcher(make_site(cars=2, robots=1, floors=10), lease_ttl_s=1e4)
    d.adapter_state(
        elevator_id="C1", health=Health.degraded, floor="9", door=DoorState.unknown, now=0.5
    )
    first = ask(d, "a", "0", "1", 1.0)
    second = ask(d, "b", "1", "0", 2.0)
    assert d.rides[second.id].state is RideState.assigned
    connect(d, "C1", Health.connected, 3.0)
    assert d.rides[second.id].elevator_id == "C0"
    assert d.rides[first.id].elevator_id == "C0"
