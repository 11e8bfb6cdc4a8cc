"""The fleet in simulated time: the dispatcher, emulated cars with their people, and robots.

Pure and deterministic for a seed: the emulator's car model and seeded people
(`elevator_adapters.emulator`), the broker's `Dispatcher` (`broker.core`) and robots that do what
their ride's instruction says and report the door as their LIDAR detector would see it (the
door's opening fraction past `OPEN`). No I/O, no clocks: hours of a building run in seconds.
`bench/dispatch.py` compares policies with it; the tests check the dispatcher's promises on it.

`simulate(site, policy, ...)` with `policy`:

- ``shared``: this broker (group assignment, shared rides, verified arrival);
- ``fcfs_exclusive``: the same broker with Open-RMF's lift policy: one ride at a time per car,
  first come first served;
- ``paper``: the paper's procedure with no broker: each robot presses the buttons itself and
  takes the first door opening after the door closed as its arrival (Palacín et al. 2023,
  Tables 2-3; robots wait for a car no other robot uses).

`barometer` gives the brokered robots a vertical displacement sensor with that noise (m).
"""

from __future__ import annotations

import itertools
import random
from dataclasses import dataclass, field

from broker.core.config import DispatchConfig, Policy
from broker.core.dispatcher import Dispatcher
from broker.core.effects import Effect, HoldDoor, PressFloor, ReleaseDoor
from broker.core.inputs import DoorState as BrokerDoor
from broker.core.inputs import Health, Observation, Progress
from broker.core.ride import Instruction, RideState, instruction
from elevator_adapters.emulator.car import Car
from elevator_adapters.emulator.runner import car_params
from elevator_adapters.emulator.simulation import CarSimulation
from site_model import Site

DT = 0.1  # simulated seconds per step
OPEN = 0.35  # door fraction from which the robot's door detector says "open"
TRANSFER_S = 6.0  # a robot driving in or out of a car
THINK_S = (20.0, 90.0)  # a robot's errand between two rides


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


@dataclass
class Robot:
    id: str
    floor: str
    legs: list[str]  # destinations still to visit
    ready_at: float = 0.0
    ride: str | None = None
    car: str | None = None
    busy_until: float = 0.0  # paper: driving in or out until then
    transfer_until: float | None = None  # brokered: driving in or out until then
    closed_at_m: float | None = None  # brokered: car elevation when the door closed
    saw_closed: bool = False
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
    waits: list[float] = field(default_factory=list)
    journeys: list[float] = field(default_factory=list)
    sim_s: float = 0.0
    max_aboard: int = 0  # most robots in one car at once (brokered policies)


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


def simulate(
    site: Site,
    policy: str,
    *,
    robots: int,
    rides: int,
    people: float,
    seed: int,
    barometer: float | None = None,
) -> Result:
    """Run the robots' missions to the end (or 4 simulated hours) under `policy`."""
    sims = {
        spec.id: CarSimulation(Car(car_params(site, spec)), rate_per_min=people, seed=seed * 7 + n)
        for n, spec in enumerate(site.elevators)
    }
    fleet = missions(site, robots, rides, seed)
    result = Result(policy, seed)
    if policy == "paper":
        _paper(sims, fleet, result)
    else:
        _brokered(site, sims, fleet, result, policy, barometer)
    return result


def _brokered(
    site: Site,
    sims: dict[str, CarSimulation],
    fleet: list[Robot],
    result: Result,
    policy: str,
    barometer: float | None,
) -> None:
    ids = (f"ride-{i}" for i in itertools.count())
    d = Dispatcher(
        site, DispatchConfig(policy=Policy(policy), lease_ttl_s=60), new_id=lambda: next(ids)
    )
    for car_id in sims:
        d.adapter_state(
            elevator_id=car_id,
            health=Health.connected,
            floor=None,
            door=BrokerDoor.unknown,
            now=0.0,
        )
    t, horizon = 0.0, 4 * 3600.0
    door_open = {car_id: False for car_id in sims}
    rng = random.Random(result.seed)

    inside: dict[str, set[str]] = {car_id: set() for car_id in sims}  # robots in each car

    def apply(effects: list[Effect]) -> None:
        for effect in effects:
            match effect:
                case PressFloor(car_id, floor):
                    sims[car_id].car.press_car_call(floor)
                case HoldDoor(car_id):
                    sims[car_id].car.set_door_hold(True)
                case ReleaseDoor(car_id):
                    sims[car_id].car.set_door_hold(False)

    while t < horizon and (any(r.legs for r in fleet) or d.rides):
        t += DT
        for sim in sims.values():
            sim.advance(DT)
        apply(d.tick(now=t))
        changed = {}
        for car_id, sim in sims.items():
            now_open = sim.car.door_fraction >= OPEN
            if now_open != door_open[car_id]:
                changed[car_id] = now_open
                door_open[car_id] = now_open
        for robot in fleet:
            if robot.ride is None:
                if robot.legs and t >= robot.ready_at:
                    ride, effects = d.request(
                        robot_id=robot.id, client_request_id=f"{robot.id}-{len(robot.legs)}",
                        origin=robot.floor, destination=robot.legs[0], footprint_m2=0.6,
                        priority=0, at_hall=True, now=t,
                    )  # fmt: skip
                    robot.ride, robot.requested_at = ride.id, t
                    apply(effects)
                continue
            ride = d.rides.get(robot.ride)
            if ride is None:  # ended
                robot.ride = None
                continue
            if t % 2.0 < DT:
                apply(d.heartbeat(robot_id=robot.id, now=t))
            act = instruction(ride)
            car = sims.get(ride.elevator_id or "")
            if act is Instruction.wait_at_hall and car is not None:
                if door_open[ride.elevator_id] and car.car.level_floor == ride.origin:
                    apply(
                        d.observe(
                            ride_id=ride.id,
                            robot_id=robot.id,
                            observation=Observation.door_open,
                            now=t,
                        )
                    )
            elif act is Instruction.stay_in_car and ride.elevator_id in changed:
                opened = changed[ride.elevator_id]
                position = car.car.position_m
                if opened and barometer is not None and robot.closed_at_m is not None:
                    # the robot's barometer: how far it went up or down since the door closed
                    moved = position - robot.closed_at_m + rng.gauss(0.0, barometer)
                    apply(
                        d.observe(
                            ride_id=ride.id,
                            robot_id=robot.id,
                            observation=Observation.displacement,
                            value=moved,
                            now=t,
                        )
                    )
                robot.closed_at_m = None if opened else position
                observation = Observation.door_opening if opened else Observation.door_closed
                apply(d.observe(ride_id=ride.id, robot_id=robot.id, observation=observation, now=t))
                after = d.rides.get(ride.id)
                if opened and after is not None and after.state is RideState.riding:
                    # told to stay: on the way (right), or at its floor but not yet verified
                    result.unverified_at_target += car.car.level_floor == ride.destination
            elif act in (Instruction.enter, Instruction.exit):
                if robot.transfer_until is None:  # start driving in or out
                    robot.transfer_until = t + TRANSFER_S
                    if act is Instruction.enter:
                        result.waits.append(t - robot.requested_at)
                elif t >= robot.transfer_until:
                    robot.transfer_until = None
                    if act is Instruction.enter:
                        inside[ride.elevator_id].add(robot.id)
                        result.max_aboard = max(result.max_aboard, len(inside[ride.elevator_id]))
                        apply(
                            d.progress(
                                ride_id=ride.id, robot_id=robot.id, progress=Progress.entered, now=t
                            )
                        )
                        continue
                    inside[ride.elevator_id].discard(robot.id)
                    left_on = car.car.level_floor
                    result.wrong_floor += left_on != ride.destination
                    result.done += left_on == ride.destination
                    result.stays += sum(1 for h in ride.history if h.event == "stay_in_car")
                    result.journeys.append(t - robot.requested_at)
                    apply(
                        d.progress(
                            ride_id=ride.id, robot_id=robot.id, progress=Progress.exited, now=t
                        )
                    )
                    robot.floor = left_on or robot.floor
                    robot.legs.pop(0)
                    robot.ride = None
                    robot.ready_at = t + rng.uniform(*THINK_S)
    result.failed = sum(1 for r in fleet for _ in r.legs)
    result.sim_s = t


def _paper(sims: dict[str, CarSimulation], fleet: list[Robot], result: Result) -> None:
    """Each robot alone, pressing the car's buttons itself (no broker, no verification)."""
    owner: dict[str, str | None] = {car_id: None for car_id in sims}
    t, horizon = 0.0, 4 * 3600.0
    rng = random.Random(result.seed)
    state: dict[str, str] = {}
    while t < horizon and (any(r.legs for r in fleet) or any(owner.values())):
        t += DT
        for sim in sims.values():
            sim.advance(DT)
        for robot in fleet:
            step = state.get(robot.id, "idle")
            if step == "idle":
                if robot.legs and t >= robot.ready_at:
                    free = [c for c, o in owner.items() if o is None]
                    if free:
                        robot.car = free[0]
                        owner[robot.car] = robot.id
                        robot.requested_at, robot.saw_closed = t, False
                        sims[robot.car].car.press_car_call(robot.floor)  # step 2
                        state[robot.id] = "call"
                continue
            car = sims[robot.car].car
            is_open = car.door_fraction >= OPEN
            if step == "call" and is_open and car.level_floor == robot.floor:  # steps 3-5
                car.set_door_hold(True)
                robot.busy_until, state[robot.id] = t + TRANSFER_S, "enter"
            elif step == "enter" and t >= robot.busy_until:  # steps 6-8
                result.waits.append(t - TRANSFER_S - robot.requested_at)
                car.press_car_call(robot.legs[0])
                car.set_door_hold(False)
                state[robot.id] = "ride"
            elif step == "ride":  # steps 10-11: the first opening after a close is "arrival"
                if not is_open:
                    robot.saw_closed = True
                elif robot.saw_closed:
                    car.set_door_hold(True)
                    robot.busy_until, state[robot.id] = t + TRANSFER_S, "exit"
            elif step == "exit" and t >= robot.busy_until:  # steps 13-14
                car.set_door_hold(False)
                if car.level_floor != robot.legs[0]:
                    result.wrong_floor += 1
                else:
                    result.done += 1
                robot.floor = car.level_floor or robot.floor
                result.journeys.append(t - robot.requested_at)
                robot.legs.pop(0)
                owner[robot.car], robot.car = None, None
                robot.ready_at = t + rng.uniform(*THINK_S)
                state[robot.id] = "idle"
    result.failed = sum(len(r.legs) for r in fleet)
    result.sim_s = t
