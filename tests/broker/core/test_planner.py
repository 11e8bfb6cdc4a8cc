from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from broker.core.planner import (
    CarProfile,
    Load,
    Stop,
    completion_times,
    feasible,
    insert_ride,
    remove_ride,
    stop_here,
)

ELEVATIONS = {str(i): 3.5 * i for i in range(6)}


def profile(robots: int | None = 2, area: float | None = 2.0) -> CarProfile:
    return CarProfile(
        elevations=ELEVATIONS,
        robots=robots,
        area_m2=area,
        speed=1.0,
        accel=0.8,
        start_delay_s=1.5,
        door_cycle_s=9.5,
    )


def insert(
    plan,
    ride_id,
    origin,
    destination,
    *,
    policy="shared",
    footprints=None,
    aboard=None,
    delayed=None,
    p=None,
    start="0",
):
    footprints = {**(footprints or {}), ride_id: (footprints or {}).get(ride_id, 0.5)}
    return insert_ride(
        p or profile(),
        start_floor=start,
        plan=plan,
        aboard=Load(aboard or {}),
        footprints=footprints,
        ride_id=ride_id,
        origin=origin,
        destination=destination,
        policy=policy,
        delayed=delayed or {},
        max_delay_s=90.0,
    )


def test_a_ride_into_an_empty_plan_is_pickup_then_dropoff() -> None:
    result = insert([], "a", "1", "4")
    assert result is not None
    assert result.plan == [Stop("1", ("a",)), Stop("4", (), ("a",))]


def test_rides_the_same_way_share_the_car() -> None:
    first = insert([], "a", "0", "5")
    second = insert(first.plan, "b", "1", "5", footprints={"a": 0.5})
    assert second is not None
    assert second.plan == [Stop("0", ("a",)), Stop("1", ("b",)), Stop("5", (), ("a", "b"))]


def test_shared_merges_stops_on_the_same_floor() -> None:
    first = insert([], "a", "1", "4")
    second = insert(first.plan, "b", "1", "4", footprints={"a": 0.5})
    assert second.plan == [Stop("1", ("a", "b")), Stop("4", (), ("a", "b"))]


def test_capacity_in_robots_is_never_exceeded() -> None:
    p = profile(robots=1, area=None)
    first = insert([], "a", "0", "5", p=p)
    second = insert(first.plan, "b", "1", "5", footprints={"a": 0.5}, p=p)
    assert second is not None
    assert feasible(p, second.plan, Load(), {"a": 0.5, "b": 0.5})
    floors = [s.floor for s in second.plan]
    assert floors.index("1") > floors.index("5")  # b boards after a left, not during


def test_capacity_in_area_is_never_exceeded() -> None:
    p = profile(robots=None, area=1.0)
    first = insert([], "a", "0", "5", footprints={"a": 0.7}, p=p)
    second = insert(first.plan, "b", "1", "5", footprints={"a": 0.7, "b": 0.7}, p=p)
    assert second.plan[0] == Stop("0", ("a",))
    assert feasible(p, second.plan, Load(), {"a": 0.7, "b": 0.7})
    assert [s.floor for s in second.plan][:2] == ["0", "5"]


def test_fcfs_exclusive_serves_one_ride_at_a_time() -> None:
    first = insert([], "a", "1", "4", policy="fcfs_exclusive")
    second = insert(first.plan, "b", "1", "4", policy="fcfs_exclusive", footprints={"a": 0.5})
    assert second.plan == [
        Stop("1", ("a",)),
        Stop("4", (), ("a",)),
        Stop("1", ("b",)),
        Stop("4", (), ("b",)),
    ]


def test_later_rides_delay_a_planned_ride_by_the_bound_at_most_in_all() -> None:
    first = insert([], "a", "1", "2")
    before = completion_times(profile(), "0", first.plan)
    # b joining a's stops would delay a (8 s of b driving in, 8 s out)
    fresh = insert(first.plan, "b", "1", "2", footprints={"a": 0.5})
    assert fresh.plan == [Stop("1", ("a", "b")), Stop("2", (), ("a", "b"))]
    assert fresh.delays["a"] == pytest.approx(16.0)
    assert completion_times(profile(), "0", fresh.plan)["a"] == pytest.approx(before["a"] + 16.0)
    # a was delayed by 80 s already: 16 s more breaks the bound, b goes after a instead
    spent = insert(first.plan, "b", "1", "2", footprints={"a": 0.5}, delayed={"a": 80.0})
    assert spent.plan[:2] == first.plan
    assert spent.delays.get("a", 0.0) == 0.0


def test_remove_ride_drops_empty_stops_but_can_keep_the_current_one() -> None:
    plan = [Stop("1", ("a",)), Stop("4", (), ("a",))]
    assert remove_ride(plan, "a") == []
    assert remove_ride(plan, "a", keep_first=True) == [Stop("1")]


def here(plan, floor, *, pickups=(), dropoffs=(), aboard=None, delayed=None, p=None):
    rides = {r for s in plan for r in (*s.pickups, *s.dropoffs)}
    return stop_here(
        p or profile(), floor=floor, plan=plan, aboard=Load(aboard or {}),
        footprints={r: 0.5 for r in rides}, pickups=pickups, dropoffs=dropoffs,
        delayed=delayed or {}, max_delay_s=90.0,
    )  # fmt: skip


def test_a_stop_on_the_way_boards_there_now_and_keeps_the_rest_in_order() -> None:
    plan = [Stop("5", (), ("a",)), Stop("3", ("b",)), Stop("5", (), ("b",))]
    found = here(plan, "3", pickups=("b",), aboard={"a": 0.5})
    assert found is not None
    new, delays = found
    assert new == [Stop("3", ("b",)), Stop("5", (), ("a", "b"))]  # the two stops at 5 merged
    # b driving in at 3 (the door is open already: no door cycle) and out at 5 with a
    assert delays == {"a": pytest.approx(16.0), "b": 0.0}
    assert completion_times(profile(), "3", new)["b"] < completion_times(profile(), "3", plan)["b"]


def test_no_stop_on_the_way_that_overfills_the_car_or_breaks_the_bound() -> None:
    plan = [Stop("5", (), ("a",)), Stop("3", ("b",)), Stop("5", (), ("b",))]
    full = profile(robots=1)
    assert here(plan, "3", pickups=("b",), aboard={"a": 0.5}, p=full) is None
    assert here(plan, "3", pickups=("b",), aboard={"a": 0.5}, delayed={"a": 85.0}) is None


def test_no_stop_on_the_way_that_finishes_the_plan_later() -> None:
    """The car passes 4 on its way down to 0 with two robots, and comes back for b: b boarding
    now saves it the stop at 4 and a start (12.25 s) but costs each rider 8 s: later in all."""
    plan = [Stop("0", (), ("a", "c")), Stop("4", ("b",)), Stop("5", (), ("b",))]
    aboard = {"a": 0.5, "c": 0.5}
    assert here(plan, "4", pickups=("b",), aboard=aboard, p=profile(robots=3)) is None
    one = [Stop("0", (), ("a",)), Stop("4", ("b",)), Stop("5", (), ("b",))]
    assert here(one, "4", pickups=("b",), aboard={"a": 0.5}) is not None  # with one rider


floors = st.sampled_from(sorted(ELEVATIONS))


@given(
    st.lists(st.tuples(floors, floors, st.sampled_from([0.3, 0.5, 0.9])), max_size=8),
    st.sampled_from(["shared", "fcfs_exclusive"]),
)
def test_every_accepted_plan_is_feasible(rides, policy) -> None:
    p = profile(robots=2, area=1.2)
    plan: list[Stop] = []
    footprints: dict[str, float] = {}
    for n, (origin, destination, footprint) in enumerate(rides):
        if origin == destination:
            continue
        ride_id = f"r{n}"
        footprints[ride_id] = footprint
        result = insert(
            plan, ride_id, origin, destination, policy=policy, footprints=footprints, p=p
        )
        if result is None:
            del footprints[ride_id]
            continue
        plan = result.plan
        assert feasible(p, plan, Load(), footprints)
        for stop in plan:
            if policy == "fcfs_exclusive":
                assert len(stop.pickups) + len(stop.dropoffs) == 1
    planned = {r for s in plan for r in s.pickups}
    assert planned == set(footprints)
