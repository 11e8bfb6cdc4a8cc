"""Missions run by a robot: the legs of a mission file (`robot_agent.mission`) on its body,
each ride through the agent (`robot_agent.agent.Agent.take_elevator`).

A ride that does not end ``completed`` (no car, a crowded car, the door not seen open) is
asked again after `retry_s`, up to `ride_tries` times; a leg that still fails ends the mission
(the robot is not where the next legs start) with an alert. `MissionRunner.results` keeps
every leg's outcome, for the demo's report.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from fleet_tasks import Clock
from robot_agent.agent import Agent, RideOutcome
from robot_agent.mission import Drive, Mission, Ride, Wait, iter_legs
from robot_agent.ports import Body
from site_model import Site

__all__ = ["LegResult", "MissionRunner"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LegResult:
    leg: Drive | Ride | Wait
    ok: bool
    started_at: float
    ended_at: float
    rides: tuple[RideOutcome, ...] = ()  # every ride asked for this leg, in order


class MissionRunner:
    def __init__(
        self,
        site: Site,
        agent: Agent,
        body: Body,
        clock: Clock,
        *,
        ride_tries: int = 3,
        retry_s: float = 20.0,
        drive_tries: int = 3,
    ) -> None:
        self.site, self.agent, self.body, self.clock = site, agent, body, clock
        self.ride_tries, self.retry_s, self.drive_tries = ride_tries, retry_s, drive_tries
        self.results: list[LegResult] = []
        self.leg: Drive | Ride | Wait | None = None  # the leg under way

    async def run(self, mission: Mission) -> bool:
        """Every leg in order; False when one failed (the mission stops there)."""
        first = mission.steps[0]
        start = getattr(first, "start_at", None)
        if start is not None:
            self.body.place(start.floor, start.waypoint)
        for leg in iter_legs(self.site, mission):
            self.leg = leg
            result = await self._leg(leg)
            self.results.append(result)
            if not result.ok:
                self.agent.status = f"mission stopped: {leg}"
                await self.agent.alert(f"mission stopped at {leg}")
                return False
        self.leg = None
        self.agent.status = "mission done"
        return True

    async def _leg(self, leg: Drive | Ride | Wait) -> LegResult:
        started = self.clock.now()
        match leg:
            case Wait(seconds):
                self.agent.status = f"waiting {seconds:g} s"
                await self.clock.sleep(seconds)
                return LegResult(leg, True, started, self.clock.now())
            case Drive(floor, waypoint):
                return LegResult(leg, await self._drive(floor, waypoint), started, self.clock.now())
            case Ride(origin, destination, _):
                rides: list[RideOutcome] = []
                for attempt in range(self.ride_tries):
                    if attempt:
                        await self.clock.sleep(self.retry_s)
                    outcome = await self.agent.take_elevator(origin, destination)
                    rides.append(outcome)
                    if outcome.completed or outcome.exited:
                        break
                    log.warning("%s: ride %s not done: %s", self.agent.robot_id, leg, outcome)
                ok = bool(rides) and (rides[-1].completed or rides[-1].exited)
                return LegResult(leg, ok, started, self.clock.now(), tuple(rides))
        raise AssertionError(f"unknown leg {leg!r}")

    async def _drive(self, floor: str, waypoint: str) -> bool:
        if self.body.floor != floor:
            await self.agent.alert(
                f"to drive to {waypoint} on floor {floor} but on {self.body.floor}"
            )
            return False
        for attempt in range(self.drive_tries):
            self.agent.status = f"driving to {waypoint} on floor {floor}"
            if await self.body.drive_to_waypoint(waypoint):
                return True
            log.info("%s: drive to %s failed (try %d)", self.agent.robot_id, waypoint, attempt + 1)
            await self.clock.sleep(2.0)
        return False
