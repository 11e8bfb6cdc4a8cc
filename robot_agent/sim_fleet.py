"""Simulated robots in one process, each a full agent: link, body, senses, missions.

`SimFleet` runs several robots as a real deployment runs one per robot: each has its own
zenoh client session to the broker (`robot_agent.link.BrokerLink`), its own simulated body in
the loop (`robot_agent.sim_robot.SimRobot`: ICP on the floor map, door and crowding from its
LIDAR, barometer and IMU), its own agent (`robot_agent.agent.Agent`) and mission runner. The
floor maps and grids are built once and shared (`SimBuilding`); the emulated cars' ground
truth is read once from zenoh and shared by the bodies (a robot's senses use it only through
the simulated LIDAR and barometer). The demo and the Table 6 replay (`broker.demo`) and the
end-to-end tests use it; `elevator-broker agent run` runs one robot alone.

`FleetReport` sums what happened: rides asked and completed, wrong floors (the car's true
floor where a robot drove out differs from the floor the broker let it out at), stuck rides (a
ride past one of its bounds: no exit, not out of the car, or ended with the robot inside).
"""

from __future__ import annotations

import asyncio
import logging
import random
import statistics
from dataclasses import dataclass, field
from typing import Any

from fleet_tasks import Clock, cancel_and_wait
from robot_agent.agent import Agent, Bounds, RideOutcome
from robot_agent.link import BrokerLink
from robot_agent.link_views import Truth
from robot_agent.mission import Mission, Ride, parse_mission
from robot_agent.runner import MissionRunner
from robot_agent.sim_robot import SimBuilding, SimRobot
from site_model import Site

__all__ = ["FleetReport", "RobotSetup", "SimFleet", "patrol"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RobotSetup:
    robot_id: str
    token: str
    missions: tuple[Mission, ...]  # run one after the other
    seed: int = 0


@dataclass
class FleetReport:
    robots: int = 0
    rides: int = 0
    completed: int = 0
    entered: int = 0
    exited: int = 0
    arrived: int = 0  # left the car on the ride's destination floor (the car's truth)
    stays: int = 0  # stops in the car it was told to stay at (people's stops on the way)
    wrong_floor: int = 0
    stuck: int = 0
    given_up: int = 0
    missions_done: int = 0
    ride_legs_s: list[float] = field(default_factory=list)
    lost_scans: int = 0
    scans: int = 0

    def line(self, **extra: Any) -> str:
        mean = statistics.fmean(self.ride_legs_s) if self.ride_legs_s else 0.0
        values = {
            "robots": self.robots,
            "rides": self.rides,
            "completed": self.completed,
            "entered": self.entered,
            "exited": self.exited,
            "arrived": self.arrived,
            "stayed_in": self.stays,
            "wrong_floor": self.wrong_floor,
            "stuck": self.stuck,
            "given_up": self.given_up,
            "missions_done": self.missions_done,
            "ride_mean_s": f"{mean:.1f}",
            "lost_scans": self.lost_scans,
            **extra,
        }
        return " ".join(f"{k}={v}" for k, v in values.items())


@dataclass
class _Robot:
    setup: RobotSetup
    link: BrokerLink
    body: SimRobot
    agent: Agent
    runner: MissionRunner
    task: asyncio.Task[bool] | None = None
    done: int = 0  # missions ended well


class SimFleet:
    def __init__(
        self,
        site: Site,
        robots: list[RobotSetup],
        *,
        connect: list[str],
        clock: Clock,
        bounds: Bounds | None = None,
        cache_dir: str | None = None,
        building: SimBuilding | None = None,
        zenoh_config: str | None = None,
    ) -> None:
        self.site, self.setups, self.connect, self.clock = site, robots, connect, clock
        self.zenoh_config = zenoh_config  # a zenoh JSON5 file the links start from (TLS)
        self.bounds = bounds or Bounds()
        self.building = building or SimBuilding(site, cache_dir=cache_dir)
        self.truths: dict[str, Truth] = {}
        self.robots: list[_Robot] = []
        self._truth_task: asyncio.Task[None] | None = None

    async def start(self) -> None:
        """Build the maps and compile the kernels (once: `SimBuilding.warm_up`), open every
        robot's link, start bodies and agents."""
        await asyncio.to_thread(self.building.warm_up)
        for setup in self.setups:
            link = await BrokerLink.open(
                self.site.name, setup.token, connect=self.connect, robot_id=setup.robot_id,
                config_file=self.zenoh_config,
            )  # fmt: skip
            body = SimRobot(setup.robot_id, self.building, self.truths, self.clock, seed=setup.seed)
            agent = Agent(setup.robot_id, link, body, self.clock, self.bounds)
            runner = MissionRunner(self.site, agent, body, self.clock)
            self.robots.append(_Robot(setup, link, body, agent, runner))
        if self.robots:
            self._truth_task = asyncio.create_task(self._follow_truth(self.robots[0].link))
        for robot in self.robots:
            await robot.agent.start()

    async def _follow_truth(self, link: BrokerLink) -> None:
        cars = [e.id for e in self.site.elevators if e.adapter.type != "none"]
        async with link.truth(cars) as feed:
            async for truth in feed:
                self.truths[truth.elevator_id] = truth

    async def run(self, duration_s: float | None = None) -> FleetReport:
        """Run every robot's mission until all end or `duration_s` of control time passed."""
        for robot in self.robots:
            await robot.body.start()
            robot.task = asyncio.create_task(self._missions(robot))
        tasks = [r.task for r in self.robots if r.task is not None]
        timeout = None if duration_s is None else duration_s / self.clock.speedup
        await asyncio.wait(tasks, timeout=timeout)
        for task in tasks:
            if task.done() and not task.cancelled() and task.exception() is not None:
                log.error("a mission failed: %r", task.exception())
        return self.report()

    async def _missions(self, robot: _Robot) -> bool:
        for mission in robot.setup.missions:
            if not await robot.runner.run(mission):
                return False
            robot.done += 1
        return True

    def report(self) -> FleetReport:
        report = FleetReport(robots=len(self.robots))
        for robot in self.robots:
            outcomes: list[RideOutcome] = [
                o for leg in robot.runner.results for o in leg.rides if o.ride_id is not None
            ]
            report.rides += len(outcomes)
            report.completed += sum(o.completed for o in outcomes)
            report.entered += sum(o.entered for o in outcomes)
            report.exited += sum(o.exited for o in outcomes)
            report.stays += sum(o.stays for o in outcomes)
            exited = [o for o in outcomes if o.exited]
            report.arrived += sum(
                e.floor == o.destination for e, o in zip(robot.body.exits, exited, strict=False)
            )
            report.given_up += sum(o.state == "cancelled" for o in outcomes)
            report.ride_legs_s += [
                r.ended_at - r.started_at
                for r in robot.runner.results
                if isinstance(r.leg, Ride) and r.ok
            ]
            report.wrong_floor += sum(e.floor != e.believed for e in robot.body.exits)
            report.stuck += robot.agent.stuck
            report.missions_done += robot.done
            senses = robot.body.senses
            if senses is not None:
                report.lost_scans += senses.localiser.lost_scans
        return report

    def status(self) -> list[tuple[str, str, str]]:
        """Per robot: its id, its true floor, what it is doing."""
        return [(r.setup.robot_id, r.body.true_floor, r.agent.status) for r in self.robots]

    async def aclose(self) -> None:
        for robot in self.robots:
            if robot.task is not None:
                await cancel_and_wait(robot.task)
            await robot.agent.aclose()
            await robot.body.aclose()
        if self._truth_task is not None:
            await cancel_and_wait(self._truth_task)
        for robot in self.robots:
            await robot.link.aclose()


def patrol(site: Site, robot_id: str, *, seed: int, legs: int = 50) -> Mission:
    """A seeded mission across the site's floors: from an office, `legs` moves to random
    waypoints, most of them on another floor (the demo's robots)."""
    rng = random.Random(seed)
    places = [
        (f.name, w)
        for f in site.floors
        for w in f.waypoints
        if not any(w in (e.outside_waypoint, e.inside_waypoint) for e in site.elevators)
    ]
    here = rng.choice(places)
    steps: list[dict[str, Any]] = [{"start_at": {"floor": here[0], "waypoint": here[1]}}]
    for _ in range(legs):
        there = rng.choice([p for p in places if p[0] != here[0]] or places)
        steps.append({"move_to": {"waypoint": there[1], "floor": there[0]}})
        here = there
    raw = {"format": "fleet-elevator-broker/mission", "version": 1, "robot": robot_id}
    return parse_mission({**raw, "steps": steps}, site, where=f"patrol of {robot_id}")
