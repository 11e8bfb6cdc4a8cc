"""The dispatcher's promises on the emulator's own car model and people, in simulated time."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bench.fleet import simulate, tower


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 1000),
    policy=st.sampled_from(["shared", "fcfs_exclusive"]),
    cars=st.integers(1, 2),
    robots=st.integers(1, 4),
    people=st.sampled_from([0.0, 1.0, 3.0]),
    barometer=st.sampled_from([None, 0.3]),
)
def test_every_ride_ends_on_its_floor_within_capacity(
    seed, policy, cars, robots, people, barometer
) -> None:
    site = tower(cars, 6, robots_per_car=2)
    result = simulate(
        site, policy, robots=robots, rides=robots * 3, people=people, seed=seed, barometer=barometer
    )
    assert result.failed == 0  # every mission leg was ridden
    assert len(result.journeys) == robots * 3
    assert result.wrong_floor == 0  # the paper's failure: never
    assert result.done == robots * 3
    assert result.max_aboard <= (1 if policy == "fcfs_exclusive" else 2)


def test_the_papers_procedure_does_leave_robots_on_wrong_floors() -> None:
    """The same world without the broker: the failure the broker removes is really there."""
    result = simulate(tower(1, 6), "paper", robots=1, rides=20, people=3.0, seed=2)
    assert len(result.journeys) == 20
    assert result.wrong_floor > 0
    broker = simulate(tower(1, 6), "shared", robots=1, rides=20, people=3.0, seed=2)
    assert broker.wrong_floor == 0
    assert broker.stays > 0  # it did meet intermediate stops, and stayed in


@pytest.mark.parametrize("speed_factor", [0.5, 0.75, 1.25, 1.5, 2.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cars_faster_or_slower_than_the_site_file_leave_no_robot_on_a_wrong_floor(
    speed_factor, seed
) -> None:
    """The broker expects the site file's 1 m/s and 0.8 m/s²; the emulated cars run
    `speed_factor` times both, and people stop them on the way. No wrong floor, every ride
    ends: a stop that cannot be verified costs a probe, never a wrong exit."""
    site = tower(2, 6, robots_per_car=2)
    result = simulate(
        site, "shared", robots=3, rides=12, people=3.0, seed=seed, speed_factor=speed_factor
    )
    assert result.wrong_floor == 0
    assert result.failed == 0
    assert result.stuck == 0
    assert result.done == 12
    assert result.stays > 0  # people did stop the cars on the way, or a stop was unverified


@pytest.mark.parametrize(("speed_factor", "accel_factor"), [(1.0, 0.5), (1.0, 2.0), (0.6, 1.5)])
def test_a_car_whose_acceleration_differs_leaves_no_robot_on_a_wrong_floor(
    speed_factor, accel_factor
) -> None:
    site = tower(1, 6)
    result = simulate(
        site, "shared", robots=2, rides=10, people=3.0, seed=5, speed_factor=speed_factor,
        accel_factor=accel_factor,
    )  # fmt: skip
    assert (result.wrong_floor, result.failed, result.stuck, result.done) == (0, 0, 0, 10)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 1000),
    cars=st.integers(1, 2),
    robots=st.integers(1, 4),
    people=st.sampled_from([0.0, 1.0, 3.0]),
    speed_factor=st.sampled_from([0.5, 1.0, 2.0]),
    barometer=st.sampled_from([None, 0.3]),
)
def test_the_oracle_verifies_every_stop_it_is_bound_for_at_once_and_never_errs(
    seed, cars, robots, people, speed_factor, barometer
) -> None:
    """Told each car's true floor at every stop, the broker has nothing left to verify: no stop
    at the floor the car was bound for is left unverified (no probe), no wrong floor, every
    ride done, whatever the car's real speed."""
    result = simulate(
        tower(cars, 6), "oracle", robots=robots, rides=robots * 3, people=people, seed=seed,
        barometer=barometer, speed_factor=speed_factor,
    )  # fmt: skip
    assert (result.wrong_floor, result.failed, result.stuck) == (0, 0, 0)
    assert result.done == len(result.journeys) == robots * 3
    assert result.unverified_stops == 0


def test_without_the_oracle_some_stops_are_left_to_verify() -> None:
    """The same world with the kinematic model alone (no barometer, cars twice as slow as the
    site file says): stops at the floor the car was bound for that it could not verify at
    once, each a probe; the oracle's count of them above is a real zero."""
    site = tower(1, 6)
    shared = simulate(site, "shared", robots=2, rides=10, people=3.0, seed=3, speed_factor=0.5)
    assert shared.unverified_stops > 0
    assert shared.wrong_floor == 0
    oracle = simulate(site, "oracle", robots=2, rides=10, people=3.0, seed=3, speed_factor=0.5)
    assert (oracle.unverified_stops, oracle.wrong_floor, oracle.done) == (0, 0, 10)
