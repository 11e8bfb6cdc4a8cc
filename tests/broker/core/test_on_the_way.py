"""A car verified at a floor its plan comes back to later (people called it there) makes its
stop there now when that finishes the plan sooner (`stops.stop_on_the_way`, `shared` only)."""

from __future__ import annotations

from broker.core.effects import HoldDoor, PressFloor
from broker.core.inputs import DoorState, Health, Observation, Progress
from broker.core.ride import RideEvent, RideState

from .conftest import make_dispatcher, make_site
from .test_dispatcher import run_world


def ask(d, robot: str, origin: str, destination: str, now: float):
    ride, _ = d.request(
        robot_id=robot, client_request_id="c", origin=origin, destination=destination,
        footprint_m2=0.5, priority=0, at_hall=True, now=now,
    )  # fmt: skip
    return ride


def see(d, ride, observation: Observation, now: float):
    return d.observe(ride_id=ride.id, robot_id=ride.robot_id, observation=observation, now=now)


def step(d, ride, progress: Progress, now: float):
    return d.progress(ride_id=ride.id, robot_id=ride.robot_id, progress=progress, now=now)


def riding_up_with_a_pick_up_after(policy: str):
    """a rides from 0 to 5; b asks from 3 to 5 once the car is bound for 5: its pick-up may not
    come before that stop, so it comes after, on the way back down."""
    d = make_dispatcher(make_site(cars=1, robots=2), policy=policy, lease_ttl_s=1e4)
    a = ask(d, "a", "0", "5", 1.0)
    see(d, a, Observation.door_open, 2.0)
    step(d, a, Progress.entered, 3.0)
    b = ask(d, "b", "3", "5", 4.0)
    assert d.rides[b.id].state is RideState.assigned
    assert [s.floor for s in d.queue("C0")] == ["5", "3", "5"]
    see(d, a, Observation.door_closed, 8.0)
    return d, a, b


def test_a_robot_boards_where_its_car_stops_on_the_way() -> None:
    d, a, b = riding_up_with_a_pick_up_after("shared")
    # the car stops at 3 for people: b sees its car's door open there
    effects = see(d, b, Observation.door_open, 15.0)
    assert d.rides[b.id].state is RideState.boarding
    assert HoldDoor("C0") in effects
    queue = d.queue("C0")
    assert [s.floor for s in queue] == ["3", "5"]
    assert queue[1].dropoffs == (a.id, b.id)
    see(d, a, Observation.door_opening, 15.2)  # a saw it too: not its floor, it stays
    assert d.rides[a.id].state is RideState.riding
    effects = step(d, b, Progress.entered, 20.0)
    assert PressFloor("C0", "5") in effects
    assert d.rides[b.id].state is RideState.riding


def test_first_come_first_served_keeps_one_ride_at_a_time() -> None:
    d, a, b = riding_up_with_a_pick_up_after("fcfs_exclusive")
    see(d, b, Observation.door_open, 15.0)
    assert d.rides[b.id].state is RideState.assigned
    assert d.rides[a.id].state is RideState.riding
    assert [s.floor for s in d.queue("C0")] == ["5", "3", "5"]


def leaving_after_the_top(max_delay_s: float = 25.0):
    """b rides from 0 to 5; a joins it at 0 for 2. Leaving at 2 before 5 would delay b past
    its bound (8 s of a driving in, then a stop at 2 with its door cycle and a start: 28 s), so
    a leaves after."""
    d = make_dispatcher(make_site(cars=1, robots=2), max_delay_s=max_delay_s, lease_ttl_s=1e4)
    b = ask(d, "b", "0", "5", 1.0)
    see(d, b, Observation.door_open, 2.0)
    a = ask(d, "a", "0", "2", 3.0)
    assert d.rides[a.id].state is RideState.boarding
    assert [s.floor for s in d.queue("C0")] == ["0", "5", "2"]
    step(d, b, Progress.entered, 4.0)
    step(d, a, Progress.entered, 5.0)
    see(d, a, Observation.door_closed, 8.0)
    see(d, b, Observation.door_closed, 8.0)
    return d, a, b


def test_a_robot_leaves_where_its_car_stops_on_the_way_verified() -> None:
    d, a, b = leaving_after_the_top()
    # the car stops at 2 for people; this car reports its floor (floor feedback)
    d.adapter_state(
        elevator_id="C0", health=Health.connected, floor="2", door=DoorState.unknown, now=15.0
    )
    see(d, a, Observation.door_opening, 15.1)
    assert d.rides[a.id].state is RideState.alighting  # told to leave: the stop is verified
    assert d.rides[b.id].state is RideState.riding
    assert [s.floor for s in d.queue("C0")] == ["2", "5"]


def test_an_unverified_stop_on_the_way_lets_nobody_out() -> None:
    d, a, b = leaving_after_the_top()
    see(d, a, Observation.door_opening, 15.1)  # the door opens, the floor not known for sure
    ride = d.rides[a.id]
    assert ride.state is RideState.riding
    assert ride.history[-1].event is RideEvent.stay_in_car
    assert d.rides[b.id].state is RideState.riding
    assert [s.floor for s in d.queue("C0")] == ["5", "2"]


def test_no_stop_on_the_way_past_the_bound() -> None:
    """b was delayed 8 s by a driving in: a driving out at 2, 8 s more, is past 12 s."""
    d, a, b = leaving_after_the_top(max_delay_s=12.0)
    d.adapter_state(
        elevator_id="C0", health=Health.connected, floor="2", door=DoorState.unknown, now=15.0
    )
    see(d, a, Observation.door_opening, 15.1)
    assert d.rides[a.id].state is RideState.riding
    assert d.rides[b.id].state is RideState.riding
    assert [s.floor for s in d.queue("C0")] == ["5", "2"]


def test_a_robot_waiting_there_boards_on_its_own_sighting_only() -> None:
    """c waits at 2 for the car, after the top; the car stops at 2 on the way up and lets a out
    (verified by the car's floor feedback). c is told to enter only once it saw the door open
    itself, and joins that stop then, once a is out (the car takes 2 robots)."""
    d, a, b = leaving_after_the_top()
    c = ask(d, "c", "2", "0", 9.0)
    assert [s.floor for s in d.queue("C0")] == ["5", "2", "0"]
    d.adapter_state(
        elevator_id="C0", health=Health.connected, floor="2", door=DoorState.unknown, now=15.0
    )
    see(d, a, Observation.door_opening, 15.1)
    assert d.rides[a.id].state is RideState.alighting
    assert d.rides[c.id].state is RideState.assigned  # not on the estimator's word
    see(d, c, Observation.door_open, 15.5)
    queue = d.queue("C0")
    assert [s.floor for s in queue] == ["2", "5", "0"]
    assert queue[0].pickups == (c.id,)
    step(d, a, Progress.exited, 20.0)
    assert d.rides[c.id].state is RideState.boarding
    assert d.rides[b.id].state is RideState.riding


def test_every_ride_completes_where_robots_join_a_stop_made_on_the_way() -> None:
    """A seeded world (people stopping the cars) where a robot joined a stop its car made on
    the way while the plan came back to that floor later for a rider: that rider's drop-off was
    once lost, and the rider left in the car. Every ride completes."""
    _, d, world = run_world(68, policy="shared", rides=14, people=0.3)
    assert d.rides == {}
    assert len(world.rides) == 14
    assert all(state is RideState.completed for state in world.rides.values())
