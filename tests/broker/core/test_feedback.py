"""The dispatcher fed by a car with feedback: its adapter reports the floor and the door."""

from __future__ import annotations

from broker.core.car import Phase
from broker.core.effects import CarChanged, HoldDoor, PressFloor, ReleaseDoor, RideChanged
from broker.core.inputs import DoorState, Health, Progress
from broker.core.ride import RideState

from .conftest import make_dispatcher, make_site


def commands(effects) -> list:
    return [e for e in effects if isinstance(e, PressFloor | HoldDoor | ReleaseDoor)]


def states(effects) -> list[RideState]:
    return [e.ride.state for e in effects if isinstance(e, RideChanged)]


def report(d, floor, door, now):
    return d.adapter_state(
        elevator_id="C0", health=Health.connected, floor=floor, door=door, now=now
    )


def one_car_ride(origin="2", destination="4"):
    d = make_dispatcher(make_site(cars=1))
    report(d, "0", DoorState.closed, 0.5)
    ride, effects = d.request(
        robot_id="rb1",
        client_request_id="c1",
        origin=origin,
        destination=destination,
        footprint_m2=0.5,
        priority=0,
        at_hall=True,
        now=1.0,
    )
    assert commands(effects) == [PressFloor("C0", origin)]
    return d, ride


def sure(d, floor: str) -> bool:
    estimate = d.cars["C0"].floor
    confident = estimate.confidence >= d.config.arrival_confidence
    return (estimate.value, estimate.source, confident) == (floor, "adapter", True)


def test_the_adapters_floor_is_trusted() -> None:
    d = make_dispatcher(make_site(cars=1))
    effects = report(d, "3", DoorState.closed, 1.0)
    car = d.cars["C0"]
    assert sure(d, "3")
    assert car.door is DoorState.closed
    assert set(effects) == {CarChanged("C0")}


def test_a_ride_driven_by_the_adapters_floor_and_door_alone() -> None:
    d, ride = one_car_ride()
    car = d.cars["C0"]
    effects = report(d, "1", DoorState.closed, 5.0)  # passing floor 1
    assert (commands(effects), states(effects)) == ([], [])
    assert sure(d, "1")
    # the door opens at the origin: the car is there, the robot is told to enter
    effects = report(d, "2", DoorState.opening, 9.0)
    assert commands(effects) == [HoldDoor("C0")]
    assert states(effects) == [RideState.boarding]
    assert car.phase is Phase.at_stop
    effects = d.progress(ride_id=ride.id, robot_id="rb1", progress=Progress.entered, now=15.0)
    assert commands(effects) == [PressFloor("C0", "4"), ReleaseDoor("C0")]
    effects = report(d, "2", DoorState.closed, 20.0)
    assert (commands(effects), states(effects)) == ([], [])
    assert car.door is DoorState.closed
    assert report(d, "3", DoorState.closed, 23.0) == [CarChanged("C0")]
    # the door opens at the destination: verified, the robot is told to leave
    effects = report(d, "4", DoorState.open, 28.0)
    assert commands(effects) == [HoldDoor("C0")]
    assert states(effects) == [RideState.arrived, RideState.alighting]
    effects = d.progress(ride_id=ride.id, robot_id="rb1", progress=Progress.exited, now=35.0)
    assert commands(effects) == [ReleaseDoor("C0")]
    assert states(effects) == [RideState.completed]
    assert d.rides == {}


def test_the_door_opening_on_another_floor_is_no_stop_of_the_ride() -> None:
    d, ride = one_car_ride()
    car = d.cars["C0"]
    # the car stops at floor 1 for somebody else on its way to the origin
    effects = report(d, "1", DoorState.opening, 5.0)
    assert (commands(effects), states(effects)) == ([], [])
    assert d.rides[ride.id].state is RideState.car_called
    assert car.phase is Phase.travelling
    assert car.asked == {"2"}
    effects = report(d, "1", DoorState.closed, 12.0)
    assert (commands(effects), states(effects)) == ([], [])
    effects = report(d, "2", DoorState.opening, 16.0)
    assert states(effects) == [RideState.boarding]


def test_a_door_without_a_floor_verifies_no_stop() -> None:
    d, ride = one_car_ride()
    effects = report(d, None, DoorState.opening, 5.0)
    assert (commands(effects), states(effects)) == ([], [])
    assert d.cars["C0"].door is DoorState.opening
    assert d.rides[ride.id].state is RideState.car_called


def test_a_floor_the_car_does_not_serve_is_ignored() -> None:
    d = make_dispatcher(make_site(cars=1))
    report(d, "2", DoorState.closed, 1.0)
    report(d, "9", DoorState.closed, 2.0)
    assert sure(d, "2")
