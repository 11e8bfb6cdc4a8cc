"""The simulated building, the robots' missions and what a run measures."""

from __future__ import annotations

import random
from dataclasses import dataclass, field, replace

from elevator_adapters.emulator.car import Car
from elevator_adapters.emulator.runner import car_params
from elevator_adapters.emulator.simulation import CarSimulation
from site_model import Site

DT = 0.1  # simulated seconds per step
OPEN = 0.35  # door fraction from which the robot's door detector says "open"
TRANSFER_S = 6.0  # a robot driving in or out of a car
THINK_S = (20.0, 90.0)  # a robot's errand between two rides
HORIZON_S = 4 * 3600.0  # a run stops after this much simulated time


def tower(cars: int, floors: int, *, robots_per_car: int = 2) -> Site:
    """A building of `floors` floors 3.5 m apart and `cars` identical cars serving them all."""
    names = [str(i) for i in range(floors)]
    hall = {"WP-E": {"x": 0.0, "y": 0.0, "theta": 1.57}, "WP-EI": {"x": 0.0, "y": 2.0}}
    return Site.model_validate(
        {
            "name": "tower",
            "floors": [
                {"name": n, "elevation": 3.5 * i, "waypoints": hall} for i, n in enumerate(names)
            ],
            "elevators": [
                {
                    "id": f"E{c + 1}",
                    "floors": names,
                    "capacity": {"robots": robots_per_car, "area_m2": 1.9},
                    "adapter": {"type": "tcp", "host": "127.0.0.1", "port": 7100 + c},
                    "outside_waypoint": "WP-E",
                    "inside_waypoint": "WP-EI",
                }
                for c in range(cars)
            ],
        }
    )


def emulated_cars(
    site: Site, *, people: float, seed: int, speed_factor: float, accel_factor: float
) -> dict[str, CarSimulation]:
    """The emulator's car model of every elevator, with its seeded people; the cars run
    `speed_factor` (`accel_factor`) times the speed (acceleration) of the site file."""
    sims = {}
    for n, spec in enumerate(site.elevators):
        params = car_params(site, spec)
        params = replace(
            params,
            speed_mps=params.speed_mps * speed_factor,
            accel_mps2=params.accel_mps2 * accel_factor,
        )
        sims[spec.id] = CarSimulation(Car(params), rate_per_min=people, seed=seed * 7 + n)
    return sims


@dataclass
class Robot:
    id: str
    floor: str
    legs: list[str]  # destinations still to visit
    ready_at: float = 0.0
    requested_at: float = 0.0


@dataclass
class Result:
    policy: str
    seed: int
    done: int = 0
    failed: int = 0
    wrong_floor: int = 0
    stays: int = 0
    unverified_at_target: int = 0  # stops at the robot's own floor that it was told to stay at
    unverified_stops: int = 0  # stops at the floor the car was bound for, not verified there
    waits: list[float] = field(default_factory=list)
    journeys: list[float] = field(default_factory=list)
    sim_s: float = 0.0
    max_aboard: int = 0  # most robots in one car at once (brokered policies)
    stuck: int = 0  # rides still in a car when the run ended (brokered policies)

    def add(self, other: Result) -> None:
        """Sum `other` into this one (a total over seeds)."""
        counts = ("done", "failed", "wrong_floor", "stays", "unverified_at_target", "stuck")
        for name in (*counts, "unverified_stops"):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.waits += other.waits
        self.journeys += other.journeys
        self.sim_s += other.sim_s
        self.max_aboard = max(self.max_aboard, other.max_aboard)


def missions(site: Site, robots: int, rides: int, seed: int) -> list[Robot]:
    """Each robot starts on a random floor with `rides // robots` random destinations."""
    rng = random.Random(seed)
    names = [f.name for f in site.floors]
    out = []
    for r in range(robots):
        floor = rng.choice(names)
        legs, here = [], floor
        for _ in range(rides // robots):
            here = rng.choice([f for f in names if f != here])
            legs.append(here)
        out.append(Robot(f"r{r}", floor, legs, ready_at=rng.uniform(0, 30)))
    return out
