from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from broker.core.floors import (
    Displacement,
    Feedback,
    FloorEstimate,
    FloorEstimator,
    Sighting,
    arrived,
    travel_time,
)

FLOORS = ("-1", "0", "1", "2", "3")
ELEVATIONS = (-3.5, 0.0, 3.5, 7.0, 10.5)


def estimator(**kw) -> FloorEstimator:
    return FloorEstimator(FLOORS, ELEVATIONS, speed=1.0, accel=0.8, **kw)


def trip(e: FloorEstimator, *, closed: float, elapsed: float, asked: set[str]) -> FloorEstimate:
    e.door_closed(closed)
    return e.door_opened(closed + elapsed, asked=frozenset(asked))


def test_travel_time_trapezoid_and_triangle() -> None:
    assert travel_time(0.0, speed=1.0, accel=0.8) == 0.0
    assert travel_time(3.5, speed=1.0, accel=0.8) == pytest.approx(3.5 + 1.25)
    assert travel_time(-3.5, speed=1.0, accel=0.8) == travel_time(3.5, speed=1.0, accel=0.8)
    # too short to reach full speed: accelerate half way, brake half way
    assert travel_time(0.4, speed=1.0, accel=0.8) == pytest.approx(2 * math.sqrt(0.5))


def test_no_evidence_means_no_confidence() -> None:
    assert estimator().estimate().confidence == pytest.approx(1 / len(FLOORS))


@pytest.mark.parametrize("evidence", [Sighting("2"), Feedback("2")])
def test_sighting_and_feedback_are_near_certain(evidence) -> None:
    estimate = estimator().observe(evidence)
    assert estimate.value == "2"
    assert estimate.confidence >= 0.999


def test_the_papers_failure_an_intermediate_stop_is_not_taken_for_arrival() -> None:
    # boarded at 2, destination -1 pressed; the car stops at 1 for a person (one floor)
    e = estimator()
    e.observe(Sighting("2"))
    estimate = trip(
        e, closed=0.0, elapsed=1.5 + travel_time(3.5, speed=1.0, accel=0.8), asked={"-1"}
    )
    assert estimate.value == "1"
    assert not arrived(estimate, "-1", threshold=0.99)


def calibrated(speed_factor: float = 1.0, delay_s: float = 1.5) -> FloorEstimator:
    """An estimator that has seen verified trips of several lengths (1, 2, 3 and 4 floors)."""
    e = estimator()
    for a, b in [("0", "1"), ("0", "3"), ("3", "-1"), ("1", "2")] * 5:
        rise = ELEVATIONS[FLOORS.index(b)] - ELEVATIONS[FLOORS.index(a)]
        elapsed = delay_s + travel_time(rise, speed=speed_factor, accel=0.8 * speed_factor)
        e.learn(from_floor=a, to_floor=b, elapsed=elapsed)
    return e


def test_a_direct_trip_is_verified_at_the_destination_once_the_car_is_known() -> None:
    e = calibrated()
    e.observe(Sighting("3"))
    estimate = trip(
        e, closed=0.0, elapsed=1.5 + travel_time(10.5, speed=1.0, accel=0.8), asked={"0"}
    )
    assert arrived(estimate, "0", threshold=0.99)


def test_an_uncalibrated_car_is_not_trusted_on_its_time_alone() -> None:
    """The same trip on a car never seen before: 3 floors at the site file's speed, or 2 at a
    slower one. Not verified; the probe (a quick re-opening at the pressed floor) decides."""
    e = estimator()
    e.observe(Sighting("3"))
    estimate = trip(
        e, closed=0.0, elapsed=1.5 + travel_time(10.5, speed=1.0, accel=0.8), asked={"0"}
    )
    assert not any(arrived(estimate, f, threshold=0.99) for f in FLOORS)
    for _ in range(3):  # probes: at the target, the door re-opens at once
        estimate = trip(e, closed=100.0, elapsed=0.3, asked={"0"})
        if arrived(estimate, "0", threshold=0.99):
            break
    assert arrived(estimate, "0", threshold=0.99)


def test_a_quick_reopen_after_pressing_the_current_floor_confirms_it() -> None:
    e = estimator()
    e.belief = {f: (0.9 if f == "0" else 0.025) for f in FLOORS}
    before = e.estimate().confidence
    estimate = trip(e, closed=0.0, elapsed=1.0, asked={"0"})
    assert estimate.value == "0"
    assert estimate.confidence > before


def test_displacement_resolves_up_or_down() -> None:
    e = estimator()
    e.observe(Sighting("1"))
    e.door_closed(0.0)
    e.observe(Displacement(-3.4))
    estimate = e.door_opened(1.5 + travel_time(3.5, speed=1.0, accel=0.8), asked=frozenset({"3"}))
    assert estimate.value == "0"  # one floor down, although the only pressed floor is above


@pytest.mark.parametrize(("speed_factor", "delay_s"), [(1.0, 1.5), (0.6, 2.5), (1.8, 1.0)])
def test_learning_finds_the_cars_speed_and_start_delay(speed_factor, delay_s) -> None:
    """The site file says 1 m/s; verified trips of several lengths tell the car's own speed
    and start delay (the speed scales the travel, the delay does not)."""
    e = calibrated(speed_factor, delay_s)
    assert e.speed_factor == pytest.approx(speed_factor, rel=0.15)
    assert e.start_delay_s == pytest.approx(delay_s, abs=0.5)


def test_a_time_nothing_explains_confirms_no_floor() -> None:
    """A trip of 1e6 s (a missed door opening, a clock gone wrong): the floors stay where the
    car could have gone (pressed 0 from 2: 2, 1 or 0), and none of them is confirmed."""
    e = estimator()
    e.observe(Sighting("2"))
    estimate = trip(e, closed=0.0, elapsed=1e6, asked={"0"})
    assert not any(arrived(estimate, f, threshold=0.99) for f in FLOORS)
    assert estimate.value in ("0", "1", "2")


@given(
    start=st.sampled_from(FLOORS),
    stop=st.sampled_from(FLOORS),
    jitter=st.floats(min_value=-0.3, max_value=0.3),
)
def test_a_verified_floor_is_the_true_floor(start: str, stop: str, jitter: float) -> None:
    """Whatever trip the car makes, a stop verified as floor F is floor F (no false arrival)."""
    e = estimator()
    e.observe(Sighting(start))
    i, k = FLOORS.index(start), FLOORS.index(stop)
    if i == k:
        elapsed = 1.0 + jitter
    else:
        elapsed = 1.5 + travel_time(ELEVATIONS[k] - ELEVATIONS[i], speed=1.0, accel=0.8) + jitter
    for target in FLOORS:
        e2 = estimator()
        e2.observe(Sighting(start))
        estimate = trip(e2, closed=0.0, elapsed=elapsed, asked={target})
        if arrived(estimate, target, threshold=0.99):
            assert target == stop


def test_a_displacement_after_a_sighting_does_not_move_a_certain_floor() -> None:
    """The car stops where another robot waits: its sighting fixes the floor; the riding
    robot's displacement of the trip that just ended must not be applied on top of it."""
    e = estimator()
    e.observe(Sighting("3"))
    e.door_closed(0.0)
    e.observe(Sighting("2"))  # the hall robot on floor 2 sees the door open
    estimate = e.observe(Displacement(-3.5))
    assert estimate.value == "2"
    assert estimate.confidence >= 0.999


@settings(max_examples=150, deadline=None)
@given(
    speed_factor=st.floats(min_value=0.5, max_value=2.0),
    accel_factor=st.floats(min_value=0.5, max_value=2.0),
    delay_s=st.floats(min_value=0.5, max_value=3.5),
    start=st.sampled_from(FLOORS),
    stops=st.lists(st.sampled_from(FLOORS), min_size=1, max_size=4),
    target=st.sampled_from(FLOORS),
    jitter=st.floats(min_value=-0.3, max_value=0.3),
)
def test_a_car_faster_or_slower_than_expected_is_never_verified_on_a_wrong_floor(
    speed_factor, accel_factor, delay_s, start, stops, target, jitter
) -> None:
    """The car runs 0.5x to 2x the site file's speed and acceleration, with its own start
    delay, and stops wherever people call it, up or down, trip after trip: an estimator that
    has never seen it verifies no stop as the target unless it is the target.

    What a car does: it stops at the pressed target when it passes it (collective control),
    and at a floor that is not the target the door re-opens without moving at most once in a
    row (someone re-opened it; then the car leaves for the target it was asked for)."""
    e = estimator()
    e.observe(Sighting(start))
    here, t, reopened = start, 0.0, False
    for planned in stops:
        i, k, a = FLOORS.index(here), FLOORS.index(planned), FLOORS.index(target)
        stop = target if i != a and min(i, k) <= a <= max(i, k) else planned
        if stop == here:
            if reopened and here != target:
                continue
            elapsed = 0.3 + abs(jitter)  # the door re-opened without moving
        else:
            rise = ELEVATIONS[FLOORS.index(stop)] - ELEVATIONS[i]
            elapsed = (
                delay_s + jitter + travel_time(rise, speed=speed_factor, accel=0.8 * accel_factor)
            )
        reopened = stop == here
        estimate = trip(e, closed=t, elapsed=elapsed, asked={target})
        if arrived(estimate, target, threshold=0.99):
            assert stop == target
            return
        here, t = stop, t + elapsed + 10.0
