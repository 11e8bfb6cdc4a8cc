"""A small discrete-event world for testing the dispatcher without any I/O.

Cars move floor to floor with the trapezoidal profile, open their doors at every floor they
stop at (the broker's car calls and seeded random stops for people), keep them open while held,
and re-open at once when the current floor is pressed. Robots follow their ride with the robot
agent's procedure (`robot_agent.procedure`): they act a delay after each change of their ride,
see the door at once when it opens or closes (the hall robot at its floor, the riding robot
inside) and drive through an open door in no time. The world checks the ground truth: the
floor a robot leaves on.
"""

from __future__ import annotations

import heapq
import itertools
import random
from collections.abc import Callable
from dataclasses import dataclass, field

from broker.core.dispatcher import Dispatcher
from broker.core.effects import HoldDoor, PressFloor, ReleaseDoor, RideChanged
from broker.core.floors import travel_time
from broker.core.inputs import Observation, Progress
from broker.core.ride import Ride, RideState, instruction
from robot_agent import procedure as proc
from site_model import Site


@dataclass
class SimCar:
    id: str
    floors: list[str]
    elevations: list[float]
    speed: float
    accel: float
    index: int = 0
    door_open: bool = False
    moving: bool = False
    held: bool = False
    calls: set[int] = field(default_factory=set)
    close_at: float | None = None
    close_token: object | None = None  # the latest scheduled closing; older ones are void


@dataclass
class SimRobot:
    id: str
    floor: str
    ride_id: str | None = None
    inside: str | None = None  # car id
    exited_on: list[tuple[str, str]] = field(default_factory=list)  # (ride id, floor)
    procedure: proc.RideProcedure | None = None


class World:
    def __init__(
        self,
        site: Site,
        dispatcher: Dispatcher,
        *,
        seed: int,
        people_stop_p: float = 0.0,
        robot_delay_s: float = 3.0,
        dwell_s: float = 3.0,
        start_delay_s: float = 1.2,
    ) -> None:
        self.site = site
        self.d = dispatcher
        self.rng = random.Random(seed)
        self.people_stop_p = people_stop_p
        self.robot_delay_s = robot_delay_s
        self.dwell_s = dwell_s
        self.start_delay_s = start_delay_s
        self.now = 0.0
        self._queue: list[tuple[float, int, Callable[[], None]]] = []
        self._seq = itertools.count()
        self.cars: dict[str, SimCar] = {}
        for spec in site.elevators:
            ordered = sorted(spec.floors, key=lambda f: site.floor(f).elevation)
            self.cars[spec.id] = SimCar(
                spec.id,
                ordered,
                [site.floor(f).elevation for f in ordered],
                spec.timing.speed_mps,
                spec.timing.accel_mps2,
                index=self.rng.randrange(len(ordered)),
            )
        self.robots: dict[str, SimRobot] = {}
        self.rides: dict[str, RideState] = {}
        self.last: dict[str, Ride] = {}  # every ride as last changed, ended ones too
        self.ride_info: dict[str, tuple[str, str]] = {}  # ride -> (robot, destination)
        self.max_aboard: dict[str, int] = {}
        self.hold_log: list[tuple[str, float, float]] = []

    # ------------------------------------------------------------- scheduling

    def at(self, t: float, action: Callable[[], None]) -> None:
        heapq.heappush(self._queue, (t, next(self._seq), action))

    def run_until(self, t_end: float, *, tick_s: float = 0.5) -> None:
        next_tick = self.now
        while True:
            t_next = self._queue[0][0] if self._queue else float("inf")
            if min(t_next, next_tick) > t_end:
                break
            if next_tick <= t_next:
                self.now = next_tick
                self.apply(self.d.tick(now=self.now))
                next_tick += tick_s
            else:
                t, _, action = heapq.heappop(self._queue)
                self.now = t
                action()
        self.now = t_end

    # ------------------------------------------------------------- the broker's effects

    def apply(self, effects: list) -> None:
        for effect in effects:
            match effect:
                case PressFloor(car_id, floor):
                    self._press(self.cars[car_id], floor)
                case HoldDoor(car_id):
                    self.cars[car_id].held = True
                case ReleaseDoor(car_id):
                    car = self.cars[car_id]
                    car.held = False
                    if car.door_open:
                        self._schedule_close(car)
                case RideChanged(ride):
                    self.rides[ride.id] = ride.state
                    self.last[ride.id] = ride
                    self.at(self.now + self.robot_delay_s, lambda r=ride.id: self._robot_acts(r))

    # ------------------------------------------------------------- robots

    def request(self, robot_id: str, origin: str, destination: str, *, footprint: float = 0.5):
        robot = self.robots.setdefault(robot_id, SimRobot(robot_id, origin))
        robot.floor = origin
        ride, effects = self.d.request(
            robot_id=robot_id,
            client_request_id=f"{robot_id}-{self.now:.3f}",
            origin=origin,
            destination=destination,
            footprint_m2=footprint,
            priority=0,
            at_hall=True,
            now=self.now,
        )
        robot.ride_id = ride.id
        robot.procedure, _ = proc.RideProcedure.start(at_hall=True)
        self.last[ride.id] = ride
        self.ride_info[ride.id] = (robot_id, destination)
        self.apply(effects)
        return ride

    def heartbeats(self, period_s: float = 2.0, until: float = 1e9) -> None:
        def beat() -> None:
            for robot in self.robots.values():
                if robot.ride_id is not None and robot.ride_id in self.d.rides:
                    self.apply(self.d.heartbeat(robot_id=robot.id, now=self.now))
            if self.now + period_s <= until:
                self.at(self.now + period_s, beat)

        self.at(self.now, beat)

    def _robot_acts(self, ride_id: str) -> None:
        ride = self.last.get(ride_id)
        if ride is not None and self.robots[ride.robot_id].ride_id == ride_id:
            self._step_robot(self.robots[ride.robot_id])

    def _step_robot(self, robot: SimRobot) -> None:
        """Run the robot's procedure on its ride and on what it sees; carry out its reports.
        A drive through an open door takes no time here: it ends in the same step."""
        for _ in range(3):
            ride = self.last.get(robot.ride_id or "")
            if ride is None or robot.procedure is None:
                return
            car = self.cars.get(ride.elevator_id or "")
            view = proc.RideView(proc.Instruction(instruction(ride).value), ride.state.value)
            robot.procedure, output = robot.procedure.step(view, self._seen(robot, car))
            for report in output.reports:
                self._report(robot, ride, car, report)
            if not output.actions:
                return

    def _seen(self, robot: SimRobot, car: SimCar | None) -> proc.Seen:
        if car is None or robot.procedure is None:
            return proc.Seen()
        phase = robot.procedure.phase
        if phase in (proc.Phase.entering, proc.Phase.inside, proc.Phase.exiting):
            driving = phase is not proc.Phase.inside
            return proc.Seen(door_open=car.door_open, arrived=driving and car.door_open)
        here = car.floors[car.index] == robot.floor and not car.moving
        return proc.Seen(door_open=here and car.door_open)

    def _report(self, robot: SimRobot, ride: Ride, car: SimCar | None, report) -> None:
        if isinstance(report, proc.ProgressReport):
            progress = Progress(report.progress.value)
            if progress is Progress.entered and car is not None:
                robot.inside = car.id
                self._count_aboard(car.id)
            elif progress is Progress.exited and car is not None:
                robot.inside = None
                robot.floor = car.floors[car.index]
                robot.exited_on.append((ride.id, robot.floor))
            effects = self.d.progress(
                ride_id=ride.id, robot_id=robot.id, progress=progress, now=self.now
            )
        else:
            effects = self.d.observe(
                ride_id=ride.id, robot_id=robot.id, now=self.now,
                observation=Observation(report.observation.value), value=report.value,
            )  # fmt: skip
        self.apply(effects)

    def _count_aboard(self, car_id: str) -> None:
        n = sum(1 for r in self.robots.values() if r.inside == car_id)
        self.max_aboard[car_id] = max(self.max_aboard.get(car_id, 0), n)

    def _tell_robots(self, car: SimCar) -> None:
        """The door opened or closed: the robots of this car see it."""
        for robot in list(self.robots.values()):
            ride = self.last.get(robot.ride_id or "")
            if ride is not None and ride.elevator_id == car.id:
                self._step_robot(robot)

    # ------------------------------------------------------------- cars

    def _press(self, car: SimCar, floor: str) -> None:
        i = car.floors.index(floor)
        if i == car.index and not car.moving:
            if not car.door_open:
                self.at(self.now + 0.8, lambda: self._open(car))
            return
        car.calls.add(i)
        if not car.moving and not car.door_open:
            self._depart(car)

    def _depart(self, car: SimCar) -> None:
        if not car.calls or car.moving:
            return
        # collective control, simplified: nearest call first, people may stop it on the way
        target = min(car.calls, key=lambda k: abs(k - car.index))
        step = 1 if target > car.index else -1
        stop = target
        for k in range(car.index + step, target, step):
            if self.rng.random() < self.people_stop_p:
                stop = k
                break
        distance = car.elevations[stop] - car.elevations[car.index]
        car.moving = True
        t = self.start_delay_s + travel_time(distance, speed=car.speed, accel=car.accel)
        self.at(self.now + t * self.rng.uniform(0.97, 1.03), lambda: self._arrive(car, stop))

    def _arrive(self, car: SimCar, index: int) -> None:
        car.index, car.moving = index, False
        car.calls.discard(index)
        self._open(car)

    def _open(self, car: SimCar) -> None:
        car.door_open = True
        self._tell_robots(car)
        self._schedule_close(car)

    def _schedule_close(self, car: SimCar) -> None:
        token = object()
        car.close_at = self.now + self.dwell_s
        car.close_token = token
        self.at(car.close_at, lambda: self._try_close(car, token))

    def _try_close(self, car: SimCar, token: object) -> None:
        if car.close_token is not token or not car.door_open:
            return
        if car.held:
            self.at(self.now + 1.0, lambda: self._try_close(car, token))
            return
        car.door_open = False
        self._tell_robots(car)
        self.at(self.now + 0.5, lambda: self._depart(car))
