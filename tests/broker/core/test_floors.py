from __future__ import annotations

import math

import pytest
from hypothesis import given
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


def test_a_direct_trip_is_verified_at_the_destination() -> None:
    e = estimator()
    e.observe(Sighting("3"))
    estimate = trip(
        e, closed=0.0, elapsed=1.5 + travel_time(10.5, speed=1.0, accel=0.8), asked={"0"}
    )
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


def test_learning_moves_the_start_delay_towards_what_is_seen() -> None:
    e = estimator()
    for _ in range(40):
        e.learn(from_floor="0", to_floor="2", elapsed=3.0 + travel_time(7.0, speed=1.0, accel=0.8))
    assert e.start_delay_s == pytest.approx(3.0, abs=0.05)
    assert e.sigma_s == pytest.approx(0.25, abs=0.05)


def test_evidence_nothing_explains_keeps_the_belief() -> None:
    e = estimator()
    e.observe(Sighting("2"))
    estimate = trip(e, closed=0.0, elapsed=1e6, asked={"0"})
    assert estimate.value == "2"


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
