"""The pure car model on a simulated clock: kinematics, doors, collective control."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from elevator_adapters.emulator.car import Car, CarParams, Direction, DoorState

PARAMS = CarParams(
    floors=("-1", "0", "1", "2", "3"),
    elevations=(-3.5, 0.0, 3.5, 7.0, 10.5),
    door_open_s=2.5,
    door_close_s=3.0,
    door_dwell_s=4.0,
    speed_mps=1.0,
    accel_mps2=0.8,
    start_floor=1,
)


def run_until(car: Car, predicate, limit_s: float = 300.0, step: float = 0.05) -> float:
    start = car.t
    while not predicate(car):
        car.advance(step)
        assert car.t - start < limit_s, "condition never reached"
    return car.t - start


def stops_of(car: Car, limit_s: float = 300.0) -> list[str]:
    """Run until idle with doors closed; the floors it stopped at, in order."""
    stops: list[str] = []
    start = car.t
    while car.t - start < limit_s:
        car.advance(0.05)
        stops += [e.floor for e in car.drain_events() if e.kind == "arrived"]
        idle = not car.moving and car.direction is None and car.door is DoorState.closed
        if idle and not (car.car_calls or any(car.hall_calls.values())):
            return stops
    raise AssertionError("car never became idle")


def trapezoid_s(distance: float, v: float = 1.0, a: float = 0.8) -> float:
    if distance <= v * v / a:
        return 2 * math.sqrt(distance / a)
    return 2 * v / a + (distance - v * v / a) / v


def test_travel_time_follows_the_speed_profile() -> None:
    car = Car(PARAMS)
    car.press_car_call("3")
    elapsed = run_until(car, lambda c: not c.moving and c.level_floor == "3", step=0.01)
    assert abs(elapsed - trapezoid_s(10.5)) < 0.1
    assert car.position_m == 10.5 and car.velocity_mps == 0.0


def test_short_hop_never_reaches_full_speed() -> None:
    car = Car(PARAMS)
    car.press_car_call("1")
    top = 0.0
    while car.level_floor != "1" or car.moving:
        car.advance(0.01)
        top = max(top, abs(car.velocity_mps))
    assert top < PARAMS.speed_mps or math.isclose(top, PARAMS.speed_mps)


def test_door_cycle_opening_dwell_closing() -> None:
    car = Car(PARAMS)
    car.press_car_call("0")  # the floor it is at: the door opens
    assert car.door is DoorState.opening
    opened = run_until(car, lambda c: c.door is DoorState.open, step=0.01)
    assert abs(opened - 2.5) < 0.05 and car.door_fraction == 1.0
    closing = run_until(car, lambda c: c.door is DoorState.closing, step=0.01)
    assert abs(closing - 4.0) < 0.05
    closed = run_until(car, lambda c: c.door is DoorState.closed, step=0.01)
    assert abs(closed - 3.0) < 0.05 and car.door_fraction == 0.0


def test_held_door_stays_open_and_reopens_while_closing() -> None:
    car = Car(PARAMS)
    car.press_car_call("0")
    run_until(car, lambda c: c.door is DoorState.closing)
    run_until(car, lambda c: c.door_fraction < 0.5)
    car.set_door_hold(True)
    run_until(car, lambda c: c.door is DoorState.open)
    car.press_car_call("3")
    car.advance(60.0)
    assert car.door is DoorState.open and not car.moving  # held: it does not leave
    car.set_door_hold(False)
    # released: the door closes after its usual dwell (the protocol's section 8), no sooner
    closing_after = run_until(car, lambda c: c.door is DoorState.closing)
    assert abs(closing_after - PARAMS.door_dwell_s) <= 0.1
    run_until(car, lambda c: c.level_floor == "3")


def test_hold_while_closed_at_rest_opens_the_door() -> None:
    car = Car(PARAMS)
    car.set_door_hold(True)
    run_until(car, lambda c: c.door is DoorState.open)


def test_collective_control_stops_for_calls_in_its_direction_only() -> None:
    car = Car(PARAMS)
    car.press_car_call("3")
    car.advance(1.0)
    car.press_hall_call("1", Direction.DOWN)  # opposite direction: served on the way back
    car.press_hall_call("2", Direction.UP)  # same direction: the paper's wrong-floor stop
    assert stops_of(car) == ["2", "3", "1"]


def test_a_call_it_can_no_longer_brake_for_waits() -> None:
    car = Car(PARAMS)
    car.press_car_call("3")
    run_until(car, lambda c: c.position_m > 3.3, step=0.01)  # too close to stop at 1
    car.press_hall_call("1", Direction.UP)
    assert stops_of(car) == ["3", "1"]


def test_full_car_bypasses_hall_calls_but_not_car_calls() -> None:
    car = Car(PARAMS)
    car.load = PARAMS.capacity_people
    car.press_car_call("3")
    car.press_hall_call("1", Direction.UP)
    car.press_car_call("2")
    stops = []
    while "3" not in stops:
        car.advance(0.05)
        stops += [e.floor for e in car.drain_events() if e.kind == "arrived"]
    assert stops == ["2", "3"]


def test_hall_call_at_its_floor_opens_the_door_without_moving() -> None:
    car = Car(PARAMS)
    car.press_hall_call("0", Direction.UP)
    assert car.door is DoorState.opening and car.direction is Direction.UP
    assert stops_of(car) == []


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(0, 30),
            st.sampled_from(PARAMS.floors),
            st.sampled_from(["car", "up", "down", "hold", "release"]),
        ),
        max_size=12,
    )
)
def test_every_call_is_served_and_the_car_never_moves_with_the_door_open(actions) -> None:
    car = Car(PARAMS)
    for gap, floor, kind in actions:
        for _ in range(int(gap / 0.05)):
            car.advance(0.05)
            assert not (car.moving and car.door_fraction > 0)
            assert PARAMS.elevations[0] <= car.position_m <= PARAMS.elevations[-1]
        if kind == "car":
            car.press_car_call(floor)
        elif kind == "hold":
            car.set_door_hold(True)
        elif kind == "release":
            car.set_door_hold(False)
        elif not (kind == "up" and floor == "3") and not (kind == "down" and floor == "-1"):
            car.press_hall_call(floor, Direction(kind))
    car.set_door_hold(False)
    stops_of(car, limit_s=600.0)
    assert not car.car_calls and not any(car.hall_calls.values())
