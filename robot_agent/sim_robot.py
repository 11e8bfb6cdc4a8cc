"""A simulated robot: the body the agent drives in simulation (`robot_agent.agent.Body`).

It keeps the truth the robot cannot see (its pose on a differential-drive base, the floor it is
on, the car it stands in) and gives the agent only what its sensors say, in the loop at the
scan rate: the pose from its own ICP on the floor map (`robot_agent.senses.Senses`, fed by the
base's wheel odometry), the door of the elevator it is at or in from its own LIDAR, the car
crowded or not, its height from the barometer and IMU (`robot_agent.altimeter`). It drives on
the pose estimate: paths planned by A* on the floor's occupancy grid (`robot_agent.planner`),
followed by `robot_agent.motion.PathFollower`.

The world comes from the emulated cars' ground truth (`Truth`, published by the emulator on
zenoh and read with `robot_agent.link.BrokerLink.truth`): where each car is, how far its door
is open, how many people are in it. A robot in a car moves with it; the floor it leaves on is
the car's true floor at that moment (`SimRobot.exits`: the check against a wrong floor).

`SimBuilding` holds what robots of one process share: the floor maps and grids.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fleet_tasks import Clock, cancel_and_wait
from robot_agent.altimeter import Barometer, Imu, VerticalFilter
from robot_agent.elevator_geometry import ElevatorGeometry
from robot_agent.errors import PlanningError
from robot_agent.floor_maps import FloorMaps
from robot_agent.grid import OccupancyGrid, floor_grid
from robot_agent.link_views import Truth
from robot_agent.motion import (
    BaseState,
    Command,
    PathFollower,
    TurnTo,
    WheelOdometry,
    into_car,
    out_of_car,
)
from robot_agent.planner import plan_path
from robot_agent.se2 import compose
from robot_agent.senses import DoorView, Percept, Senses
from site_model import Site

__all__ = ["Exit", "SimBuilding", "SimRobot"]

FloatArray = NDArray[np.float64]
STEP_S = 0.05  # control period of the base
SCAN_S = 0.1  # the LIDAR's period (10 Hz)
PERSON_M = 0.2  # radius of a person seen by the LIDAR


class SimBuilding:
    """A site's floors for simulated robots: maps (for ICP) and occupancy grids (for A*),
    built once per geometry file and shared by every robot of the process."""

    def __init__(self, site: Site, *, cache_dir: str | None = None) -> None:
        self.site = site
        self.maps = FloorMaps(site, cache_dir=cache_dir)
        self._grids: dict[str, OccupancyGrid] = {}

    def grid(self, floor: str) -> OccupancyGrid:
        if floor not in self._grids:
            self._grids[floor] = floor_grid(self.maps.scene(floor))
        return self._grids[floor]

    def elevator(self, floor: str, elevator_id: str) -> ElevatorGeometry:
        return self.maps.scene(floor).elevator(elevator_id)

    def pose(self, floor: str, waypoint: str) -> FloatArray:
        wp = self.site.floor(floor).waypoints[waypoint]
        return np.array([wp.x, wp.y, wp.theta])

    def warm_up(self) -> None:
        """Build every floor's map and grid and run each compiled kernel once (a scan
        localised, a path planned), as a robot does before it starts: numba compiles a kernel
        at its first call when its cache does not match (a new checkout, a new numba), and
        that first call can take seconds, which would stall every robot, car and timer of
        the process mid-ride."""
        self.maps.prepare()
        floor = next((f for f in self.site.floors if f.waypoints), None)
        if floor is None:  # no waypoint anywhere: no robot will scan or plan
            return
        names = list(floor.waypoints)
        start, goal = self.pose(floor.name, names[0]), self.pose(floor.name, names[-1])
        senses = Senses(self.maps, floor=floor.name, pose=start, seed=0)
        senses.step(true_pose=start, floor=floor.name, odometry=np.zeros(3))
        plan_path(self.grid(floor.name), start, goal)


@dataclass(frozen=True)
class Exit:
    """Where the robot left a car: the car, its true floor then, the floor it believed."""

    elevator_id: str
    floor: str | None
    believed: str


@dataclass
class _Motion:
    controller: PathFollower | TurnTo
    done: asyncio.Future[bool]
    deadline: float


@dataclass
class SimRobot:
    robot_id: str
    building: SimBuilding
    truths: Mapping[str, Truth]  # every car's latest ground truth, kept by the owner
    clock: Clock
    seed: int = 0
    drive_timeout_s: float = 300.0
    exits: list[Exit] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._true_floor = ""
        self._base = BaseState(0.0, 0.0, 0.0)
        self._in_car: str | None = None
        self._waypoint: str | None = None
        self._senses: Senses | None = None
        self._odometry: WheelOdometry | None = None
        self._odometry_since_scan = np.zeros(3)
        self._percept: Percept | None = None
        self._motion: _Motion | None = None
        self._barometer = Barometer(self._rng)
        self._imu = Imu(self._rng)
        self._vertical = VerticalFilter()
        self._car_position: tuple[float, float, float] | None = None  # t, z, vz of the car
        self._task: asyncio.Task[None] | None = None

    # -- set-up ---------------------------------------------------------------------------
    def place(self, floor: str, waypoint: str) -> None:
        """Put the robot at `waypoint` of `floor` (the mission's ``start_at``)."""
        pose = self.building.pose(floor, waypoint)
        self._true_floor, self._in_car, self._waypoint = floor, None, waypoint
        self._base = BaseState(*pose)
        self._odometry = WheelOdometry(pose, self._rng)
        if self._senses is None:
            self._senses = Senses(self.building.maps, floor=floor, pose=pose, seed=self.seed)
        else:
            self._senses.set_floor(floor, pose)
        self._percept = None

    async def start(self) -> None:
        if self._task is None:
            self._task = asyncio.create_task(self._run(), name=f"{self.robot_id}-body")

    async def aclose(self) -> None:
        if self._task is not None:
            await cancel_and_wait(self._task)
            self._task = None

    # -- what the agent sees (robot_agent.agent.Body) ---------------------------------------
    @property
    def floor(self) -> str:
        assert self._senses is not None, "place() first"
        return self._senses.localiser.floor

    @property
    def at_waypoint(self) -> str | None:
        return self._waypoint

    @property
    def true_floor(self) -> str:
        return self._true_floor

    @property
    def in_car(self) -> str | None:
        return self._in_car

    @property
    def senses(self) -> Senses | None:
        return self._senses

    @property
    def percept(self) -> Percept | None:
        return self._percept

    def hall_waypoint(self, elevator_id: str) -> str:
        return self.building.site.elevator(elevator_id).outside_waypoint

    def door(self, elevator_id: str) -> DoorView | None:
        seen = self._percept.door if self._percept is not None else None
        return seen if seen is not None and seen.elevator_id == elevator_id else None

    def height_m(self) -> float | None:
        return self._vertical.height_m if self._vertical.started else None

    async def drive_to_waypoint(self, waypoint: str) -> bool:
        """Plan on the floor it believes it is on, from its pose estimate, and follow."""
        floor = self.floor
        goal = self.building.pose(floor, waypoint)
        try:
            path = plan_path(self.building.grid(floor), self._estimate(), goal)
        except PlanningError:  # no way there from where it believes it is
            return False
        self._waypoint = None
        arrived = await self._move(PathFollower(path))
        self._waypoint = waypoint if arrived else None
        return arrived

    async def drive_into(self, elevator_id: str) -> bool:
        self._waypoint = None
        arrived = await self._move(PathFollower(into_car(self._geometry(elevator_id))))
        if arrived:
            self._in_car = elevator_id
        return arrived

    async def drive_out_of(self, elevator_id: str, floor: str) -> bool:
        """Drive from the car out to its hall waypoint; `floor`: where the robot believes it
        is leaving (the broker's word), which map it localises on from now."""
        truth = self.truths.get(elevator_id)
        if self._in_car is not None:
            self._true_floor = (truth.floor if truth else None) or self._true_floor
            self.exits.append(Exit(elevator_id, truth.floor if truth else None, floor))
            self._in_car = None
        assert self._senses is not None
        if self._senses.localiser.floor != floor:
            self._senses.set_floor(floor, self._estimate())
        self._waypoint = None
        arrived = await self._move(PathFollower(out_of_car(self._geometry(elevator_id))))
        self._waypoint = self.hall_waypoint(elevator_id) if arrived else None
        return arrived

    async def turn_to_door(self, elevator_id: str) -> None:
        u = self._geometry(elevator_id).u
        await self._move(TurnTo(math.atan2(-u[1], -u[0])))

    # -- the simulation -------------------------------------------------------------------
    def _geometry(self, elevator_id: str) -> ElevatorGeometry:
        return self.building.elevator(self.floor, elevator_id)

    def _estimate(self) -> FloatArray:
        """The pose it believes (its true pose where it was placed, before its first scan)."""
        return self._base.pose if self._percept is None else self._percept.pose_estimate

    async def _move(self, controller: PathFollower | TurnTo) -> bool:
        if self._motion is not None and not self._motion.done.done():
            self._motion.done.set_result(False)
        done: asyncio.Future[bool] = asyncio.get_running_loop().create_future()
        self._motion = _Motion(controller, done, self.clock.now() + self.drive_timeout_s)
        try:
            return await done
        finally:
            if self._motion is not None and self._motion.done is done:
                self._motion = None
                self._base = BaseState(self._base.x, self._base.y, self._base.theta)

    async def _run(self) -> None:
        last = self.clock.now()
        since_scan = SCAN_S
        while True:
            await self.clock.sleep(STEP_S)
            now = self.clock.now()
            dt, last = min(now - last, 4 * STEP_S), now
            if dt <= 0 or self._senses is None:
                continue
            self._drive(dt, now)
            self._ride_along()
            self._altimeter(now)
            since_scan += dt
            if since_scan >= SCAN_S:
                since_scan = 0.0
                self._scan()

    def _drive(self, dt: float, now: float) -> None:
        motion = self._motion
        if motion is None or motion.done.done():
            return
        if now > motion.deadline:
            motion.done.set_result(False)
            return
        command = Command(0.0, 0.0)
        if self._percept is None or self._percept.pose_ok:  # never drive on a lost pose
            command = motion.controller.command(self._estimate())
        if command.arrived:
            motion.done.set_result(True)
            return
        before, self._base = self._base, self._base.step(command.v, command.w, dt)
        assert self._odometry is not None
        delta = self._odometry.update(before, self._base)
        self._odometry_since_scan = compose(self._odometry_since_scan, delta)

    def _ride_along(self) -> None:
        """In a car, the robot is on the car's floor (the last it stood level at)."""
        if self._in_car is None:
            return
        truth = self.truths.get(self._in_car)
        if truth is not None and truth.floor is not None:
            self._true_floor = truth.floor

    def _height(self, now: float) -> tuple[float, float]:
        """The robot's true height and vertical acceleration."""
        truth = self.truths.get(self._in_car) if self._in_car else None
        if truth is None:
            self._car_position = None
            return self.building.site.floor(self._true_floor).elevation, 0.0
        z = truth.position_m
        if self._car_position is None:
            self._car_position = (now, z, 0.0)
            return z, 0.0
        t0, z0, v0 = self._car_position
        if now - t0 < 0.2:
            return z0, 0.0
        v = (z - z0) / (now - t0)
        self._car_position = (now, z, v)
        return z, max(-2.0, min(2.0, (v - v0) / (now - t0)))

    def _altimeter(self, now: float) -> None:
        z, accel = self._height(now)
        if (force := self._imu.poll(now, accel)) is not None:
            self._vertical.predict(now, force)
        if (pressure := self._barometer.poll(now, z)) is not None:
            self._vertical.update(now, pressure)

    def _scan(self) -> None:
        assert self._senses is not None
        fractions: dict[str, float] = {}
        for car_id, truth in self.truths.items():
            if truth.floor == self._true_floor:
                fractions[car_id] = truth.door_fraction
        self._percept = self._senses.step(
            true_pose=self._base.pose,
            floor=self._true_floor,
            odometry=self._odometry_since_scan,
            door_fractions=fractions,
            people=self._people(),
        )
        self._odometry_since_scan = np.zeros(3)

    def _people(self) -> FloatArray | None:
        """People in the car the robot stands at or in, as circles in its corners."""
        car_id = self._in_car
        if car_id is None and self._waypoint is not None:
            car_id = next(
                (
                    e.id
                    for e in self.building.site.elevators
                    if e.outside_waypoint == self._waypoint and e.id in self.truths
                ),
                None,
            )
        truth = self.truths.get(car_id) if car_id else None
        if truth is None or truth.load <= 0 or truth.floor != self._true_floor:
            return None
        car = self.building.elevator(self._true_floor, truth.elevator_id)
        lateral = np.array([car.u[1], -car.u[0]])
        spots = [
            car.inside + car.u * s * 0.4 + lateral * t * 0.45
            for s, t in ((1, -1), (1, 1), (-1, -1), (-1, 1), (1, 0), (0, -1), (0, 1))
        ]
        chosen = spots[: min(truth.load, len(spots))]
        return np.array([[x, y, PERSON_M] for x, y in chosen])
