"""Simulated people: seeded, reproducible, and they make a robot's car stop on the way."""

from __future__ import annotations

import pytest

from elevator_adapters.emulator.car import Car, CarParams
from elevator_adapters.emulator.simulation import CarSimulation
from tests.elevator_adapters.test_car import PARAMS


def robot_rides(sim: CarSimulation, rides: int = 20) -> tuple[int, int]:
    """Ride 0 -> 3 and back `rides` times, as a robot would (door held while boarding).

    Returns (rides, rides where the door first opened at a floor other than the destination).
    """
    wrong = 0
    for n in range(rides):
        origin, destination = ("0", "3") if n % 2 == 0 else ("3", "0")
        sim.car.press_car_call(origin)  # the call: the device presses the car button
        _wait(sim, lambda o=origin: sim.car.level_floor == o and sim.car.door_fraction == 1.0)
        sim.car.set_door_hold(True)
        sim.advance(3.0)  # the robot drives in
        sim.car.press_car_call(destination)
        sim.car.set_door_hold(False)
        _wait(sim, lambda: sim.car.moving)
        first_open = None
        while first_open is None:
            for event in sim.advance(0.5):
                if event.kind == "door_opened":
                    first_open = event.floor
        wrong += first_open != destination
    return rides, wrong


def _wait(sim: CarSimulation, predicate, limit_s: float = 900.0) -> None:
    start = sim.t
    while not predicate():
        sim.advance(0.1)
        assert sim.t - start < limit_s, "timed out in simulated time"


def test_same_seed_same_run() -> None:
    runs = []
    for _ in range(2):
        sim = CarSimulation(Car(PARAMS), rate_per_min=2.0, seed=42)
        sim.advance(1800.0)
        runs.append((sim.stops, sim.served))
    assert runs[0] == runs[1] and runs[0][1] > 0


def test_other_seed_other_run() -> None:
    a = CarSimulation(Car(PARAMS), rate_per_min=2.0, seed=1)
    b = CarSimulation(Car(PARAMS), rate_per_min=2.0, seed=2)
    a.advance(1800.0)
    b.advance(1800.0)
    assert a.stops != b.stops


def test_advance_granularity_does_not_change_the_run() -> None:
    a = CarSimulation(Car(PARAMS), rate_per_min=3.0, seed=7)
    b = CarSimulation(Car(PARAMS), rate_per_min=3.0, seed=7)
    a.advance(600.0)
    for _ in range(6000):
        b.advance(0.1)
    assert a.stops == b.stops


def test_people_are_carried_to_their_floor() -> None:
    sim = CarSimulation(Car(PARAMS), rate_per_min=1.0, seed=3)
    sim.advance(3600.0)
    arrived = sim._next_id
    waiting = sum(len(q) for q in sim.waiting.values())
    assert sim.served + len(sim.riding) + waiting == arrived
    assert sim.served > 0.8 * arrived


def test_no_people_no_intermediate_stops() -> None:
    sim = CarSimulation(Car(PARAMS), rate_per_min=0.0, seed=1)
    assert robot_rides(sim) == (20, 0)


def test_people_rate_sets_how_often_a_robot_stops_on_the_way() -> None:
    wrong = {rate: robot_rides(CarSimulation(Car(PARAMS), rate_per_min=rate, seed=5))[1]
             for rate in (0.5, 6.0)}  # fmt: skip
    assert 0 < wrong[0.5] < wrong[6.0]
    # reproducible: the same seed gives the same count
    assert robot_rides(CarSimulation(Car(PARAMS), rate_per_min=6.0, seed=5))[1] == wrong[6.0]


def test_negative_rate_is_refused() -> None:
    with pytest.raises(ValueError):
        CarSimulation(Car(CarParams(("a", "b"), (0.0, 3.0))), rate_per_min=-1)
