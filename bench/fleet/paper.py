"""The paper's procedure with no broker (Palacín et al. 2023, Tables 2-3), as the baseline.

Each robot waits for a car no other robot uses, presses its buttons itself and takes the first
door opening after the door closed as its arrival (step 11): the failure the broker removes.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from enum import StrEnum

from bench.fleet.model import DT, HORIZON_S, OPEN, THINK_S, TRANSFER_S, Result, Robot
from elevator_adapters.emulator.car import Car
from elevator_adapters.emulator.simulation import CarSimulation


class Step(StrEnum):
    idle = "idle"  # on an errand, or waiting for a free car
    call = "call"  # car called to its floor (step 2), waiting for the door (steps 3-5)
    enter = "enter"  # door held, driving in (step 6)
    ride = "ride"  # destination pressed, door released (steps 7-10)
    exit = "exit"  # "arrived" (step 11): door held, driving out (steps 12-14)


@dataclass
class PaperRobot:
    robot: Robot
    step: Step = Step.idle
    car_id: str | None = None
    busy_until: float = 0.0  # driving in or out until then
    saw_closed: bool = False


class PaperFleet:
    def __init__(self, sims: dict[str, CarSimulation], fleet: list[Robot], result: Result) -> None:
        self.sims, self.result = sims, result
        self.robots = [PaperRobot(r) for r in fleet]
        self.owner: dict[str, str | None] = {car_id: None for car_id in sims}
        self.rng = random.Random(result.seed)
        self.t = 0.0

    def run(self) -> None:
        while self.t < HORIZON_S and self._busy():
            self.t += DT
            for sim in self.sims.values():
                sim.advance(DT)
            for robot in self.robots:
                self._act(robot)
        self.result.failed = sum(len(p.robot.legs) for p in self.robots)
        self.result.sim_s = self.t

    def _busy(self) -> bool:
        return any(p.robot.legs for p in self.robots) or any(self.owner.values())

    def _act(self, p: PaperRobot) -> None:
        if p.step is Step.idle:
            self._take_a_free_car(p)
            return
        car = self.sims[p.car_id or ""].car
        is_open = car.door_fraction >= OPEN
        if p.step is Step.call and is_open and car.level_floor == p.robot.floor:  # steps 3-5
            car.set_door_hold(True)
            p.busy_until, p.step = self.t + TRANSFER_S, Step.enter
        elif p.step is Step.enter and self.t >= p.busy_until:  # steps 6-8
            self.result.waits.append(self.t - TRANSFER_S - p.robot.requested_at)
            car.press_car_call(p.robot.legs[0])
            car.set_door_hold(False)
            p.step = Step.ride
        elif p.step is Step.ride:  # steps 10-11: the first opening after a close is "arrival"
            if not is_open:
                p.saw_closed = True
            elif p.saw_closed:
                car.set_door_hold(True)
                p.busy_until, p.step = self.t + TRANSFER_S, Step.exit
        elif p.step is Step.exit and self.t >= p.busy_until:  # steps 13-14
            self._leave(p, car)

    def _take_a_free_car(self, p: PaperRobot) -> None:
        robot = p.robot
        if not robot.legs or self.t < robot.ready_at:
            return
        free = [c for c, o in self.owner.items() if o is None]
        if not free:
            return
        p.car_id = free[0]
        self.owner[p.car_id] = robot.id
        robot.requested_at, p.saw_closed = self.t, False
        self.sims[p.car_id].car.press_car_call(robot.floor)  # step 2
        p.step = Step.call

    def _leave(self, p: PaperRobot, car: Car) -> None:
        robot = p.robot
        car.set_door_hold(False)
        if car.level_floor != robot.legs[0]:
            self.result.wrong_floor += 1
        else:
            self.result.done += 1
        robot.floor = car.level_floor or robot.floor
        self.result.journeys.append(self.t - robot.requested_at)
        robot.legs.pop(0)
        self.owner[p.car_id or ""], p.car_id = None, None
        robot.ready_at = self.t + self.rng.uniform(*THINK_S)
        p.step = Step.idle
