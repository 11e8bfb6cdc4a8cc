"""The work of one input with many rides waiting at the hall: counted insertion searches
(`Dispatcher.insertion_searches`), never timed."""

from __future__ import annotations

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
