from __future__ import annotations

import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from broker.core.car import Mode
from broker.core.effects import HoldDoor, PressFloor, ReleaseDoor, RideChanged
from broker.core.errors import (
    IllegalTransition,
    NoCarInService,
    NotRideOwner,
    RequestConflict,
    RobotBusy,
    SameFloor,
    UnknownFloor,
)
from broker.core.holds import HoldCaps
from broker.core.inputs import DoorState, Health, Observation, Progress
from broker.core.ride import RideState, replay

from .conftest import make_dispatcher, make_site
from .world import World


def commands(effects) -> list:
    return [e for e in effects if isinstance(e, PressFloor | HoldDoor | ReleaseDoor)]


def states(effects) -> list[RideState]:
    return [e.ride.state for e in effects if isinstance(e, RideChanged)]


def request(d, robot="rb1", crid="c1", origin="2", destination="0", now=1.0, at_hall=True):
    return d.request(
        robot_id=robot,
        client_request_id=crid,
        origin=origin,
        destination=destination,
        footprint_m2=0.5,
        priority=0,
        at_hall=at_hall,
        now=now,
    )


def test_the_papers_ride_step_by_step(paper_site) -> None:
    d = make_dispatcher(paper_site)
    ride, effects = request(d)
    assert states(effects) == [
        RideState.requested,
        RideState.queued,
        RideState.assigned,
        RideState.car_called,
    ]
    assert commands(effects) == [PressFloor("E1", "2")]  # step 2: call the car to floor 2
    effects = d.observe(
        ride_id=ride.id, robot_id="rb1", observation=Observation.door_opening, now=10.0
    )
    assert commands(effects) == [HoldDoor("E1")]  # step 4: keep open
    assert states(effects) == [RideState.boarding]
    effects = d.progress(ride_id=ride.id, robot_id="rb1", progress=Progress.entered, now=18.0)
    assert commands(effects) == [PressFloor("E1", "0"), ReleaseDoor("E1")]  # steps 7, 8
    assert states(effects) == [RideState.riding]
    d.observe(ride_id=ride.id, robot_id="rb1", observation=Observation.door_closed, now=25.0)
    effects = d.observe(
        ride_id=ride.id, robot_id="rb1", observation=Observation.door_opening, now=25.0 + 9.75
    )
    # a car never seen before: 2 floors at the site file's speed, or 1 at a slower one
    assert states(effects) == [RideState.riding]  # stay_in_car, where the paper's robot left
    for probe in range(3):  # each probe: the target pressed again as the door closes ...
        t = 40.0 + 10.0 * probe
        effects = d.observe(
            ride_id=ride.id, robot_id="rb1", observation=Observation.door_closed, now=t
        )
        assert commands(effects) == [PressFloor("E1", "0")]
        effects = d.observe(  # ... and at the target the door re-opens at once
            ride_id=ride.id, robot_id="rb1", observation=Observation.door_opening, now=t + 0.5
        )
        if d.rides[ride.id].state is not RideState.riding:
            break
    assert commands(effects) == [HoldDoor("E1")]  # step 12
    assert states(effects) == [RideState.arrived, RideState.alighting]
    effects = d.progress(ride_id=ride.id, robot_id="rb1", progress=Progress.exited, now=45.0)
    assert commands(effects) == [ReleaseDoor("E1")]  # step 14
    assert states(effects) == [RideState.completed]
    assert d.rides == {}


def test_an_intermediate_stop_tells_the_robot_to_stay(paper_site) -> None:
    d = make_dispatcher(paper_site)
    ride, _ = request(d, origin="3", destination="-1")
    d.observe(ride_id=ride.id, robot_id="rb1", observation=Observation.door_opening, now=5.0)
    d.progress(ride_id=ride.id, robot_id="rb1", progress=Progress.entered, now=10.0)
    d.observe(ride_id=ride.id, robot_id="rb1", observation=Observation.door_closed, now=15.0)
    # the car stops one floor down for a person: the paper's robot got out here
    effects = d.observe(
        ride_id=ride.id, robot_id="rb1", observation=Observation.door_opening, now=15.0 + 6.25
    )
    assert states(effects) == [RideState.riding]
    told = next(e.ride for e in effects if isinstance(e, RideChanged))
    assert told.history[-1].event == "stay_in_car"
    assert commands(effects) == []
    # when the door closes the destination is pressed again
    effects = d.observe(
        ride_id=ride.id, robot_id="rb1", observation=Observation.door_closed, now=30.0
    )
    assert commands(effects) == [PressFloor("E1", "-1")]


def test_requests_are_idempotent(paper_site) -> None:
    d = make_dispatcher(paper_site)
    ride, _ = request(d)
    again, effects = request(d, now=2.0)
    assert again.id == ride.id
    assert effects == []
    with pytest.raises(RequestConflict):
        request(d, destination="3")
    with pytest.raises(RobotBusy):
        request(d, crid="c2")
    assert len(d.rides) == 1


def test_bad_requests_are_refused_with_the_reason(paper_site) -> None:
    d = make_dispatcher(paper_site)
    with pytest.raises(UnknownFloor, match="'7'"):
        request(d, destination="7")
    with pytest.raises(SameFloor):
        request(d, destination="2")
    ride, _ = request(d)
    with pytest.raises(NotRideOwner):
        d.progress(ride_id=ride.id, robot_id="intruder", progress=Progress.entered, now=2.0)
    with pytest.raises(IllegalTransition):
        d.progress(ride_id=ride.id, robot_id="rb1", progress=Progress.exited, now=2.0)


def test_a_robot_not_yet_at_the_hall_is_not_given_a_car(paper_site) -> None:
    d = make_dispatcher(paper_site)
    ride, effects = request(d, at_hall=False)
    assert commands(effects) == []
    assert d.rides[ride.id].state is RideState.queued
    effects = d.progress(ride_id=ride.id, robot_id="rb1", progress=Progress.at_hall, now=5.0)
    assert commands(effects) == [PressFloor("E1", "2")]


def test_a_vanished_robot_never_blocks_the_car(paper_site) -> None:
    d = make_dispatcher(paper_site, lease_ttl_s=5.0)
    ride, _ = request(d)
    d.observe(ride_id=ride.id, robot_id="rb1", observation=Observation.door_opening, now=3.0)
    assert d.cars["E1"].door_held
    effects = d.tick(now=9.0)  # no heartbeat since 3.0
    assert ReleaseDoor("E1") in commands(effects)
    assert states(effects)[-1] is RideState.expired
    assert not d.cars["E1"].door_held


def test_no_hold_outlives_the_stop_cap_even_with_heartbeats(paper_site) -> None:
    d = make_dispatcher(paper_site, holds=HoldCaps(request_s=10.0, stop_total_s=30.0))
    ride, _ = request(d)
    d.observe(ride_id=ride.id, robot_id="rb1", observation=Observation.door_opening, now=0.0)
    released_at = None
    for t in range(1, 40):
        effects = d.heartbeat(robot_id="rb1", now=float(t)) + d.tick(now=float(t))
        if ReleaseDoor("E1") in commands(effects):
            released_at = t
            break
    assert released_at == 30
    failed = [e.ride for e in effects if isinstance(e, RideChanged)][-1]
    assert failed.state is RideState.failed
    assert "door hold" in (failed.failure_reason or "")


def test_fire_mode_lets_riders_out_at_the_next_floor_and_moves_waiting_rides() -> None:
    site = make_site(cars=2)
    d = make_dispatcher(site)
    world = World(site, d, seed=4)
    world.heartbeats()
    rider = world.request("rb1", "0", "5")
    world.run_until(30.0)
    assert d.rides[rider.id].state is RideState.riding
    car = d.rides[rider.id].elevator_id
    world.request("rb2", "3", "1")
    effects = d.set_mode(elevator_id=car, mode=Mode.fire, reason="drill", actor="op", now=world.now)
    world.apply(effects)
    assert d.rides[rider.id].target != "5"
    world.run_until(200.0)
    ride_states = world.rides
    assert ride_states[rider.id] is RideState.failed
    floor_left = world.robots["rb1"].exited_on[-1][1]
    assert floor_left != "5"
    others = [r for r in ride_states if r != rider.id]
    assert all(ride_states[r] is RideState.completed for r in others)


def test_out_of_service_with_no_other_car_fails_waiting_rides_with_a_reason(paper_site) -> None:
    d = make_dispatcher(paper_site)
    request(d)
    effects = d.set_mode(
        elevator_id="E1", mode=Mode.out_of_service, reason="maintenance", actor="op", now=2.0
    )
    failed = [e.ride for e in effects if isinstance(e, RideChanged)][-1]
    assert failed.state is RideState.failed
    assert "E1 is out_of_service (maintenance)" in (failed.failure_reason or "")


def test_an_unreachable_device_takes_the_car_out_of_assignment(paper_site) -> None:
    d = make_dispatcher(paper_site)
    d.adapter_state(
        elevator_id="E1", health=Health.unavailable, floor=None, door=DoorState.unknown, now=1.0
    )
    ride, effects = request(d, now=2.0)
    assert commands(effects) == []
    assert d.rides[ride.id].state is RideState.queued
    effects = d.adapter_state(
        elevator_id="E1", health=Health.connected, floor=None, door=DoorState.unknown, now=3.0
    )
    assert commands(effects) == [PressFloor("E1", "2")]


def test_a_restarted_dispatcher_resumes_every_ride() -> None:
    site = make_site(cars=2)
    d = make_dispatcher(site)
    world = World(site, d, seed=11, people_stop_p=0.2)
    world.heartbeats()
    for i, (o, dst) in enumerate([("0", "5"), ("4", "1"), ("2", "3"), ("5", "0")]):
        world.at(i * 4.0, lambda i=i, o=o, dst=dst: world.request(f"rb{i}", o, dst))
    world.run_until(25.0)
    before = {r.id: r.state for r in d.rides.values()}
    assert len(set(before.values())) > 1  # a mix of states to restore
    fresh = make_dispatcher(site)
    world.d = fresh
    world.apply(fresh.restore(list(d.rides.values()), now=world.now))
    assert set(fresh.rides) == set(before)
    world.run_until(600.0)
    assert all(world.rides[r] is RideState.completed for r in before), world.rides
    for robot in world.robots.values():
        for ride_id, floor in robot.exited_on:
            assert floor == world.ride_info[ride_id][1]


def test_a_ride_restored_while_boarding_is_driven_to_its_destination(paper_site) -> None:
    """The restored stop is the ride's pickup; its drop-off must be planned too, or the robot
    that enters is never taken anywhere (found by the replicas' takeover test)."""
    d = make_dispatcher(paper_site)
    ride, _ = request(d)
    d.observe(ride_id=ride.id, robot_id="rb1", observation=Observation.door_opening, now=10.0)
    fresh = make_dispatcher(paper_site)
    effects = fresh.restore(list(d.rides.values()), now=12.0)
    assert commands(effects) == [HoldDoor("E1")]
    effects = fresh.progress(ride_id=ride.id, robot_id="rb1", progress=Progress.entered, now=18.0)
    assert commands(effects) == [PressFloor("E1", "0"), ReleaseDoor("E1")]
    assert states(effects) == [RideState.riding]


@pytest.mark.parametrize(("ageing", "first"), [(0.1, "old"), (0.01, "new")])
def test_ageing_lets_an_old_ride_pass_a_newer_higher_priority_one(
    paper_site, ageing, first
) -> None:
    d = make_dispatcher(paper_site, ageing_per_s=ageing)
    request(d, robot="old", at_hall=False, now=0.0)
    d.request(
        robot_id="new",
        client_request_id="n",
        origin="1",
        destination="3",
        footprint_m2=0.5,
        priority=5,
        at_hall=False,
        now=100.0,
    )
    # old: 0 + ageing * 100 s against new: 5 + 0
    assert d.waiting(now=100.0)[0].robot_id == first


def run_world(seed: int, *, policy: str, rides: int, people: float, cars: int = 2, robots: int = 2):
    site = make_site(cars=cars, robots=robots)
    d = make_dispatcher(site, policy=policy)
    world = World(site, d, seed=seed, people_stop_p=people)
    world.heartbeats()
    rng = random.Random(seed)
    names = [f.name for f in site.floors]
    for i in range(rides):
        origin, destination = rng.sample(names, 2)
        world.at(
            rng.uniform(0, 120), lambda i=i, o=origin, t=destination: world.request(f"rb{i}", o, t)
        )
    world.run_until(3000.0)
    return site, d, world


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    policy=st.sampled_from(["shared", "fcfs_exclusive"]),
    rides=st.integers(1, 14),
    people=st.sampled_from([0.0, 0.3, 0.6]),
)
def test_scheduler_invariants_under_finite_load(seed, policy, rides, people) -> None:
    site, d, world = run_world(seed, policy=policy, rides=rides, people=people)
    # every ride was served or failed with a reason: nothing is left waiting
    assert d.rides == {}
    assert len(world.rides) == rides
    for ride_id, state in world.rides.items():
        assert state.terminal
        assert state is RideState.completed, (ride_id, state)
    # no robot ever left on a floor that was not its destination (the paper: 2 of 15)
    for robot in world.robots.values():
        for ride_id, floor in robot.exited_on:
            assert floor == world.ride_info[ride_id][1]
    # a car never carried more robots than its capacity; the baseline never shares
    capacity = 1 if policy == "fcfs_exclusive" else site.elevators[0].capacity.robots
    assert all(n <= capacity for n in world.max_aboard.values())


def test_every_history_replays_to_its_recorded_state() -> None:
    site = make_site()
    d = make_dispatcher(site)
    world = World(site, d, seed=5, people_stop_p=0.3)
    world.heartbeats()
    changes: list = []
    apply = world.apply

    def recording(effects):
        changes.extend(e.ride for e in effects if isinstance(e, RideChanged))
        apply(effects)

    world.apply = recording
    for i, (o, t) in enumerate([("0", "4"), ("3", "1"), ("5", "2")]):
        world.at(i * 3.0, lambda i=i, o=o, t=t: world.request(f"rb{i}", o, t))
    world.run_until(600.0)
    assert {r.state for r in changes} >= {RideState.queued, RideState.riding, RideState.completed}
    for ride in changes:
        assert replay(ride.history) is ride.state


def test_fire_mode_at_a_stop_lets_the_riders_out_right_there() -> None:
    site = make_site(cars=1, robots=2)
    d = make_dispatcher(site)
    a, _ = request(d, robot="a", crid="a", origin="0", destination="5", now=0.0)
    b, _ = request(d, robot="b", crid="b", origin="0", destination="3", now=0.0)
    d.observe(ride_id=a.id, robot_id="a", observation=Observation.door_open, now=1.0)
    d.progress(ride_id=a.id, robot_id="a", progress=Progress.entered, now=5.0)
    d.progress(ride_id=b.id, robot_id="b", progress=Progress.entered, now=6.0)
    d.observe(ride_id=a.id, robot_id="a", observation=Observation.door_closed, now=10.0)
    # the robots' barometers tell the floor of a car whose speed is not known yet
    d.observe(ride_id=a.id, robot_id="a", observation=Observation.displacement, value=10.4, now=20)
    d.observe(
        ride_id=a.id, robot_id="a", observation=Observation.door_opening, now=10.0 + 1.5 + 11.75
    )
    assert d.rides[b.id].state is RideState.alighting  # b arrived at 3, a rides on to 5
    assert d.rides[a.id].state is RideState.riding
    effects = d.set_mode(elevator_id="C0", mode=Mode.fire, reason="alarm", actor="panel", now=25.0)
    assert states(effects) == [RideState.riding, RideState.arrived, RideState.alighting]
    assert d.rides[a.id].target == "3"
    d.progress(ride_id=b.id, robot_id="b", progress=Progress.exited, now=30.0)
    effects = d.progress(ride_id=a.id, robot_id="a", progress=Progress.exited, now=32.0)
    failed = [e.ride for e in effects if isinstance(e, RideChanged)][-1]
    assert failed.state is RideState.failed
    assert "left the car at floor 3" in (failed.failure_reason or "")
    assert ReleaseDoor("C0") in commands(effects)
    with pytest.raises(NoCarInService):
        request(d, robot="c", crid="c", origin="1", destination="4", now=40.0)


def test_a_crowded_car_is_not_sent_straight_back() -> None:
    site = make_site(cars=2)
    d = make_dispatcher(site)
    ride, _ = request(d, origin="1", destination="4", now=0.0)
    first = d.rides[ride.id].elevator_id
    effects = d.progress(ride_id=ride.id, robot_id="rb1", progress=Progress.crowded, now=5.0)
    assert d.rides[ride.id].elevator_id not in (None, first)
    assert any(isinstance(e, PressFloor) and e.elevator_id != first for e in effects)


def test_progress_reports_can_be_sent_again(paper_site) -> None:
    d = make_dispatcher(paper_site)
    ride, _ = request(d, at_hall=False)
    d.progress(ride_id=ride.id, robot_id="rb1", progress=Progress.at_hall, now=2.0)
    assert d.progress(ride_id=ride.id, robot_id="rb1", progress=Progress.at_hall, now=3.0) == []
    d.observe(ride_id=ride.id, robot_id="rb1", observation=Observation.door_open, now=4.0)
    d.progress(ride_id=ride.id, robot_id="rb1", progress=Progress.entered, now=6.0)
    assert d.progress(ride_id=ride.id, robot_id="rb1", progress=Progress.entered, now=7.0) == []
    assert d.rides[ride.id].state is RideState.riding


def test_fire_on_every_car_fails_the_rides_still_waiting() -> None:
    site = make_site(cars=1)
    d = make_dispatcher(site)
    waiting, _ = request(d, robot="w", crid="w", origin="1", destination="4", at_hall=False)
    effects = d.set_mode(elevator_id="C0", mode=Mode.fire, reason="alarm", actor="panel", now=5.0)
    failed = [e.ride for e in effects if isinstance(e, RideChanged) and e.ride.id == waiting.id]
    assert failed[-1].state is RideState.failed
    assert "no new rides start" in (failed[-1].failure_reason or "")


def test_an_operator_releasing_the_holds_lets_the_door_go_and_fails_who_has_not_entered(
    paper_site,
) -> None:
    d = make_dispatcher(paper_site)
    ride, _ = request(d)
    d.observe(ride_id=ride.id, robot_id="rb1", observation=Observation.door_opening, now=3.0)
    assert d.cars["E1"].door_held
    released, effects = d.release_holds(elevator_id="E1", actor="operator:ann", now=4.0)
    assert released == [ride.id]
    assert ReleaseDoor("E1") in commands(effects)
    assert not d.cars["E1"].door_held
    failed = [e.ride for e in effects if isinstance(e, RideChanged)][-1]
    assert failed.state is RideState.failed
    assert failed.failure_reason == "operator:ann released the door hold"
    assert failed.history[-1].actor == "operator:ann"
    again, effects = d.release_holds(elevator_id="E1", actor="operator:ann", now=5.0)
    assert again == []
    assert not commands(effects)


def test_a_robot_getting_out_keeps_its_ride_when_an_operator_releases_the_door(paper_site) -> None:
    d = make_dispatcher(paper_site)
    ride, _ = request(d)
    d.observe(ride_id=ride.id, robot_id="rb1", observation=Observation.door_opening, now=3.0)
    d.progress(ride_id=ride.id, robot_id="rb1", progress=Progress.entered, now=4.0)
    d.observe(ride_id=ride.id, robot_id="rb1", observation=Observation.door_closed, now=5.0)
    d.observe(
        ride_id=ride.id, robot_id="rb1", observation=Observation.displacement, value=-7.0, now=14.0
    )
    d.observe(ride_id=ride.id, robot_id="rb1", observation=Observation.door_opening, now=15.0)
    assert d.rides[ride.id].state is RideState.alighting
    released, effects = d.release_holds(elevator_id="E1", actor="operator:ann", now=16.0)
    assert released == [ride.id]
    assert ReleaseDoor("E1") in commands(effects)
    assert d.rides[ride.id].state is RideState.alighting
    d.heartbeat(robot_id="rb1", now=17.0)
    assert not d.cars["E1"].holds.grants  # a heartbeat does not take the hold back
