"""The work of one input with many rides waiting at the hall: counted insertion searches
(`Dispatcher.insertion_searches`), never timed."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from broker.core.ride import RideState

from .conftest import make_dispatcher, make_site

WAITING = 1000
TRIES = 16  # DispatchConfig.assign_tries


def ask(d, robot: str, *, now: float, footprint: float = 0.3, priority: int = 0, trip=("0", "3")):
    ride, _ = d.request(
        robot_id=robot, client_request_id="c", origin=trip[0], destination=trip[1],
        footprint_m2=footprint, priority=priority, at_hall=True, now=now,
    )  # fmt: skip
    return ride


def stuck_car_with_queue():
    """One car called for a ride from 0 to 3, with a bound (`max_delay_s`) of 5 s: every ride
    from 3 down boards at the stop where that ride leaves (a car never makes two stops in a
    row on one floor), which delays it by a robot's drive (8 s) at least: every such search
    fails and the rides wait at the hall."""
    d = make_dispatcher(make_site(cars=1, robots=2), max_delay_s=5.0, lease_ttl_s=1e4)
    late = ask(d, "late", now=1.0)
    assert d.rides[late.id].state is RideState.car_called
    now = 60.0
    for i in range(WAITING):
        ask(d, f"w{i:04}", now=now, trip=("3", "0"))
    queued = [r for r in d.rides.values() if r.state is RideState.queued]
    assert len(queued) == WAITING
    return d, late, now


def test_nothing_changed_costs_no_search_whatever_the_queue():
    d, _, now = stuck_car_with_queue()
    before = d.insertion_searches
    for k in range(5):
        d.tick(now=now + 0.2 * (k + 1))
    assert d.insertion_searches == before  # every waiting ride failed on this car as it is
    ask(d, "one-more", now=now + 2.0, trip=("3", "0"))
    assert d.insertion_searches == before + 1  # only the new ride is searched
    assert d.rides[next(reversed(d.rides))].state is RideState.queued


def test_a_changed_plan_costs_at_most_the_bound_in_rank_order():
    d, late, now = stuck_car_with_queue()
    ranked = [r.id for r in d.waiting(now=now)]
    d.cancel(ride_id=late.id, actor="op", now=now + 0.1, reason="test")  # the car is free
    before = d.insertion_searches
    d.tick(now=now + 0.2)
    assert 1 <= d.insertion_searches - before <= TRIES
    given = [rid for rid in ranked if d.rides[rid].state is not RideState.queued]
    assert given and given == ranked[: len(given)]  # the best ranked first, nobody skipped
    before = d.insertion_searches
    d.tick(now=now + 0.4)
    assert d.insertion_searches - before <= TRIES


def test_a_ride_that_fits_no_car_is_never_searched_and_takes_no_try():
    d = make_dispatcher(make_site(cars=1, robots=2, area=2.0))
    for i in range(50):
        ask(d, f"big{i}", now=1.0 + i * 1e-3, footprint=2.5)  # larger than the car
    assert d.insertion_searches == 0
    fits = ask(d, "small", now=2.0)
    assert d.rides[fits.id].state is not RideState.queued  # not kept waiting behind them
    assert d.insertion_searches == 1


def test_time_going_back_forgets_the_failures():
    d, _, now = stuck_car_with_queue()
    before = d.insertion_searches
    d.tick(now=now - 100.0)  # an earlier time: the late ride may still be within its bound
    assert d.insertion_searches > before


def test_a_plan_holds_at_most_the_horizon_and_the_rest_wait_in_rank_order():
    d = make_dispatcher(make_site(cars=1, robots=2), max_plan_rides=3, lease_ttl_s=1e4)
    rides = [ask(d, f"r{i}", now=1.0 + i) for i in range(6)]
    planned = [r for r in rides if d.rides[r.id].elevator_id is not None]
    assert [r.id for r in planned] == [r.id for r in rides[:3]]  # first come, first planned
    assert all(d.rides[r.id].state is RideState.queued for r in rides[3:])
    before = d.insertion_searches
    for k in range(5):  # the full plan costs the waiting rides no search
        d.tick(now=10.0 + k)
    assert d.insertion_searches == before
    d.cancel(ride_id=rides[0].id, actor="op", now=20.0, reason="test")  # room for one more
    d.tick(now=20.2)
    assert d.rides[rides[3].id].elevator_id is not None
    assert all(d.rides[r.id].state is RideState.queued for r in rides[4:])


def _at_floors(d, floors: list[str], *, now: float) -> None:
    from broker.core.inputs import DoorState, Health

    for car_id, floor in zip(d.cars, floors, strict=True):
        d.adapter_state(
            elevator_id=car_id, health=Health.connected, floor=floor, door=DoorState.closed,
            now=now,
        )  # fmt: skip


def test_of_many_idle_cars_only_the_nearest_are_searched():
    d = make_dispatcher(make_site(cars=20, floors=10), lease_ttl_s=1e4)
    _at_floors(d, [str(i % 10) for i in range(20)], now=0.5)
    before = d.insertion_searches
    ride = ask(d, "r", now=1.0, trip=("7", "2"))
    assert d.insertion_searches - before <= 2  # the two cars at floor 7, not all twenty
    assert d.rides[ride.id].elevator_id == "C7"  # of the two, the first in the site's order


def _probe(origin: str, destination: str):
    """A new ride ("new", 0.3 m²) that is not asked for: only its insertions are computed."""
    from broker.core.ride import new_ride

    return new_ride(
        ride_id="new", robot_id="probe", client_request_id="c", origin=origin,
        destination=destination, footprint_m2=0.3, priority=0, at=0.0, robot_at_hall=True,
    )  # fmt: skip


def _insertion(d, car, origin: str, destination: str):
    """The cheapest insertion of the probe ride into the car's plan, as `assign` searches it."""
    from broker.core import assignment
    from broker.core.planner import Load, insert_ride

    aboard = {
        r.id: r.footprint_m2
        for r in d.rides.values()
        if r.state in assignment.ABOARD and r.elevator_id == car.id
    }
    in_plan = {rid: d.rides[rid].footprint_m2 for rid in car.ride_ids() if rid in d.rides}
    return insert_ride(
        car.profile, start_floor=assignment.start_floor(car), plan=car.plan,
        aboard=Load(aboard), footprints={**in_plan, "new": 0.3}, ride_id="new",
        origin=origin, destination=destination, policy=d.config.policy,
        delayed=car.delayed, max_delay_s=d.config.max_delay_s,
        locked=1 if car.phase is not assignment.Phase.idle else 0,
    )  # fmt: skip


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    floors=st.lists(st.integers(0, 5), min_size=6, max_size=6),
    trips=st.lists(st.tuples(st.integers(0, 5), st.integers(0, 5)), min_size=1, max_size=14),
)
def test_branch_and_bound_gives_the_car_a_search_of_every_car_gives(floors, trips):
    """Before each request, the cheapest insertion over every car (ties to the earlier car)
    is computed by brute force; the dispatcher must give the ride that car."""
    d = make_dispatcher(make_site(cars=6, floors=6), lease_ttl_s=1e4)
    _at_floors(d, [str(f) for f in floors], now=0.5)
    now = 1.0
    for k, (a, b) in enumerate(trips):
        if a == b:
            continue
        now += 1.0
        d.tick(now=now)  # settle anything pending, so the request's assign handles only it
        if any(r.state is RideState.queued for r in d.rides.values()):
            return  # a ride waits: the next assign considers it first; not this test's case
        expected, best = None, None
        for car in d.cars.values():
            if not car.assignable:
                continue
            if sum(rid in d.rides for rid in car.ride_ids()) >= d.config.max_plan_rides:
                continue
            found = _insertion(d, car, str(a), str(b))
            if found is not None and (best is None or found.cost_s < best):
                expected, best = car.id, found.cost_s
        ride = ask(d, f"r{k}", now=now, trip=(str(a), str(b)))
        assert d.rides[ride.id].elevator_id == expected


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    floors=st.lists(st.integers(0, 5), min_size=4, max_size=4),
    trips=st.lists(st.tuples(st.integers(0, 5), st.integers(0, 5)), min_size=1, max_size=12),
    probe=st.tuples(st.integers(0, 5), st.integers(0, 5)),
    gaps=st.lists(st.floats(0.1, 20.0), min_size=12, max_size=12),
)
def test_no_insertion_costs_less_than_the_cars_bound(floors, trips, probe, gaps):
    """Whatever the cars are doing (idle, bound for a stop, standing at one), no insertion of a
    ride into a car's plan costs less than `car_bound` says: the search may skip a car on it."""
    from broker.core import assignment

    if probe[0] == probe[1]:
        return
    d = make_dispatcher(make_site(cars=4, floors=6), lease_ttl_s=1e4)
    _at_floors(d, [str(f) for f in floors], now=0.5)
    now = 1.0
    for k, ((a, b), gap) in enumerate(zip(trips, gaps, strict=False)):
        now += gap
        d.tick(now=now)
        if a != b:
            ask(d, f"r{k}", now=now, trip=(str(a), str(b)))
    ride = _probe(str(probe[0]), str(probe[1]))
    for car in d.cars.values():
        found = _insertion(d, car, ride.origin, ride.destination)
        if found is not None:
            assert assignment.car_bound(car, ride) <= found.cost_s + 1e-9, (car.id, car.plan)


def test_a_car_bound_for_its_only_stop_is_bounded_by_that_stop_exactly():
    """a rides from 0 to 5 and the car is bound there: a ride from 3 to 1 can only come after
    that stop, and appended there it delays nobody, so its cost is the bound itself; the plain
    bound from where the car is would be far lower and leave the car in every search."""
    from broker.core import assignment
    from broker.core.inputs import Observation, Progress

    d = make_dispatcher(make_site(cars=1, floors=6), lease_ttl_s=1e4)
    a = ask(d, "a", now=1.0, trip=("0", "5"))
    d.observe(ride_id=a.id, robot_id="a", observation=Observation.door_open, now=2.0)
    d.progress(ride_id=a.id, robot_id="a", progress=Progress.entered, now=3.0)
    d.observe(ride_id=a.id, robot_id="a", observation=Observation.door_closed, now=8.0)
    car = d.cars["C0"]
    assert [s.floor for s in car.plan] == ["5"] and car.phase is not assignment.Phase.idle
    for origin, destination in (("3", "1"), ("5", "2")):
        ride = _probe(origin, destination)
        found = _insertion(d, car, origin, destination)
        assert found is not None
        bound = assignment.car_bound(car, ride)
        assert bound <= found.cost_s + 1e-9
        plain = assignment.lower_bound(car.profile, assignment.start_floor(car), ride)
        assert plain < bound
        if origin == "3":  # after the stop at 5, delaying nobody: the bound is exact
            assert abs(bound - found.cost_s) < 1e-9
