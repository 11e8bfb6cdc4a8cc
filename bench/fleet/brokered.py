"""The broker's loop: the dispatcher, the emulated cars and robots running the ride procedure.

Every step of `DT` simulated seconds: the cars advance, the dispatcher ticks, and each robot
runs `robot_agent.procedure.RideProcedure` on its ride's instruction and on what it perceives
(the door of its car, a waypoint reached after `TRANSFER_S`, its height if it has a
barometer); its reports go to the dispatcher, the dispatcher's presses and holds to the cars.
The ground truth is checked where the robot leaves the car.

With `oracle`, each car also tells the dispatcher its true floor whenever its door starts to
open (`adapter_state(floor=...)` with the emulated car's `level_floor`), as an elevator with
floor feedback does: the same broker with nothing left to verify, the lower bound of what
verification costs.
"""

from __future__ import annotations

import itertools
import math
import random
from dataclasses import dataclass

from bench.fleet.model import DT, HORIZON_S, OPEN, THINK_S, TRANSFER_S, Result, Robot
from broker.core.car import Phase as CarPhase
from broker.core.config import DispatchConfig, Policy
from broker.core.dispatcher import Dispatcher
from broker.core.effects import Effect, HoldDoor, PressFloor, ReleaseDoor, RideChanged
from broker.core.inputs import DoorState as BrokerDoor
from broker.core.inputs import Health, Observation, Progress
from broker.core.ride import Ride, RideState, instruction
from elevator_adapters.emulator.simulation import CarSimulation
from robot_agent import procedure as proc
from site_model import Site

HEARTBEAT_S = 2.0


@dataclass
class Rider:
    """A robot with its ride: the procedure it runs and where it drives to."""

    robot: Robot
    ride_id: str | None = None
    procedure: proc.RideProcedure | None = None
    driving_until: float | None = None  # reaches the waypoint it drives to then
    requests: int = 0  # rides it asked for


class BrokeredFleet:
    def __init__(
        self,
        site: Site,
        sims: dict[str, CarSimulation],
        fleet: list[Robot],
        result: Result,
        *,
        policy: str,
        barometer: float | None,
        oracle: bool = False,
    ) -> None:
        ids = (f"ride-{i}" for i in itertools.count())
        config = DispatchConfig(policy=Policy(policy), lease_ttl_s=60)
        self.d = Dispatcher(site, config, new_id=lambda: next(ids))
        self.sims, self.result, self.barometer, self.oracle = sims, result, barometer, oracle
        self.opening: dict[str, bool] = {car_id: False for car_id in sims}  # door seen opening
        self.riders = [Rider(r) for r in fleet]
        self.rides: dict[str, Ride] = {}  # every ride as last reported, ended ones too
        self.rng = random.Random(result.seed)
        self.t = 0.0
        for car_id in sims:
            self.d.adapter_state(
                elevator_id=car_id, health=Health.connected, floor=None, door=BrokerDoor.unknown,
                now=0.0,
            )  # fmt: skip

    def run(self) -> None:
        while self.t < HORIZON_S and self._busy():
            self.t += DT
            for sim in self.sims.values():
                sim.advance(DT)
            if self.oracle:
                self._floor_feedback()
            self.apply(self.d.tick(now=self.t))
            for rider in self.riders:
                self._rider_step(rider)
        self.result.failed = sum(len(r.robot.legs) for r in self.riders)
        self.result.stuck = sum(
            1 for r in self.riders if r.ride_id and self.rides[r.ride_id].state.robot_in_car
        )
        self.result.sim_s = self.t

    def _busy(self) -> bool:
        return any(r.robot.legs for r in self.riders) or bool(self.d.rides)

    def apply(self, effects: list[Effect]) -> None:
        for effect in effects:
            match effect:
                case PressFloor(car_id, floor):
                    self.sims[car_id].car.press_car_call(floor)
                case HoldDoor(car_id):
                    self.sims[car_id].car.set_door_hold(True)
                case ReleaseDoor(car_id):
                    self.sims[car_id].car.set_door_hold(False)
                case RideChanged(ride):
                    self.rides[ride.id] = ride

    def _floor_feedback(self) -> None:
        """The oracle: each car reports its true floor as its door starts to open."""
        for car_id, sim in self.sims.items():
            car = sim.car
            opening = car.door is not BrokerDoor.closed and car.level_floor is not None
            if opening and not self.opening[car_id]:
                self.apply(
                    self.d.adapter_state(
                        elevator_id=car_id, health=Health.connected, floor=car.level_floor,
                        door=BrokerDoor.unknown, now=self.t,
                    )
                )  # fmt: skip
            self.opening[car_id] = opening

    # -- one robot --------------------------------------------------------------------------
    def _rider_step(self, rider: Rider) -> None:
        if rider.ride_id is None:
            self._maybe_request(rider)
            return
        ride = self.rides[rider.ride_id]
        if self.t % HEARTBEAT_S < DT and not ride.terminal:
            self.apply(self.d.heartbeat(robot_id=rider.robot.id, now=self.t))
        assert rider.procedure is not None
        view = proc.RideView(proc.Instruction(instruction(ride).value), ride.state.value)
        rider.procedure, output = rider.procedure.step(view, self._seen(rider, ride))
        for action in output.actions:
            self._start(rider, action)
        for report in output.reports:
            self._report(rider, ride, report)
        if rider.procedure.phase is proc.Phase.over:
            self._finish(rider)

    def _maybe_request(self, rider: Rider) -> None:
        robot = rider.robot
        if not robot.legs or self.t < robot.ready_at:
            return
        ride, effects = self.d.request(
            robot_id=robot.id, client_request_id=f"{robot.id}-{rider.requests}",
            origin=robot.floor, destination=robot.legs[0], footprint_m2=0.6, priority=0,
            at_hall=True, now=self.t,
        )  # fmt: skip
        self.rides[ride.id] = ride
        self.apply(effects)
        rider.requests += 1
        rider.ride_id, robot.requested_at = ride.id, self.t
        rider.procedure, _ = proc.RideProcedure.start(at_hall=True)

    def _seen(self, rider: Rider, ride: Ride) -> proc.Seen:
        """What the robot perceives: the door of its car (in the hall, only when the car is
        at its floor), its waypoint reached, its height (barometer noise on each reading)."""
        sim = self.sims.get(ride.elevator_id or "")
        arrived = rider.driving_until is not None and self.t >= rider.driving_until
        if arrived:
            rider.driving_until = None
        assert rider.procedure is not None
        if sim is None:
            return proc.Seen(arrived=arrived)
        car = sim.car
        in_car = rider.procedure.phase in (proc.Phase.entering, proc.Phase.inside)
        door_open = car.door_fraction >= OPEN and (in_car or car.level_floor == rider.robot.floor)
        height = None
        if in_car and self.barometer is not None:
            height = car.position_m + self.rng.gauss(0.0, self.barometer / math.sqrt(2))
        return proc.Seen(door_open=door_open, arrived=arrived, height_m=height)

    def _start(self, rider: Rider, action: proc.Action) -> None:
        if isinstance(action, proc.DriveTo):
            rider.driving_until = self.t + TRANSFER_S
            if action.waypoint is proc.Waypoint.inside:
                self.result.waits.append(self.t - rider.robot.requested_at)
        # TurnToDoor: instant here

    def _report(self, rider: Rider, ride: Ride, report: proc.Report) -> None:
        robot_id = rider.robot.id
        if isinstance(report, proc.ProgressReport):
            progress = Progress(report.progress.value)
            if progress is Progress.entered:
                self._count_aboard(ride.elevator_id or "")
            elif progress is Progress.exited:
                self._left_car(rider, ride)
            self.apply(
                self.d.progress(ride_id=ride.id, robot_id=robot_id, progress=progress, now=self.t)
            )
            return
        observation = Observation(report.observation.value)
        self.apply(
            self.d.observe(
                ride_id=ride.id, robot_id=robot_id, observation=observation, now=self.t,
                value=report.value,
            )
        )  # fmt: skip
        after = self.rides[ride.id]
        if observation is Observation.door_opening and after.state is RideState.riding:
            # told to stay: on the way (right), or at its floor but not yet verified
            car_id = ride.elevator_id or ""
            floor = self.sims[car_id].car.level_floor
            self.result.unverified_at_target += floor == ride.destination
            planned = self.d.cars[car_id]
            bound_for = planned.plan[0].floor if planned.plan else None
            at_stop = planned.phase is CarPhase.at_stop
            self.result.unverified_stops += floor == bound_for and not at_stop

    def _count_aboard(self, car_id: str) -> None:
        aboard = sum(
            1
            for r in self.riders
            if r.ride_id is not None
            and r.procedure is not None
            and r.procedure.phase in (proc.Phase.inside, proc.Phase.exiting)
            and self.rides[r.ride_id].elevator_id == car_id
        )
        self.result.max_aboard = max(self.result.max_aboard, aboard)

    def _left_car(self, rider: Rider, ride: Ride) -> None:
        """The ground truth where the robot leaves the car."""
        left_on = self.sims[ride.elevator_id or ""].car.level_floor
        self.result.wrong_floor += left_on != ride.destination
        self.result.done += left_on == ride.destination
        self.result.stays += sum(1 for h in ride.history if h.event == "stay_in_car")
        self.result.journeys.append(self.t - rider.robot.requested_at)
        rider.robot.floor = left_on or rider.robot.floor

    def _finish(self, rider: Rider) -> None:
        ride = self.rides[rider.ride_id or ""]
        robot = rider.robot
        if ride.state is RideState.completed:
            robot.legs.pop(0)
            robot.ready_at = self.t + self.rng.uniform(*THINK_S)
        else:  # aborted: the leg is ridden again later (from where the robot is)
            robot.ready_at = self.t + THINK_S[0]
        rider.ride_id, rider.procedure = None, None
