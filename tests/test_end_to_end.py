"""Whole rides: the broker over HTTP, the emulated car and its device over TCP, people calling
the car on the way, and a robot that follows the robot agent's own ride procedure
(`robot_agent.procedure`) and sees the door as its LIDAR detector would (the emulator's ground
truth stands in for it).

This is the paper's experiment (Tables 6-7) with the broker in the middle: there, 2 of 15 rides
ended on the wrong floor because the car stopped for people on the way. Here none may. The
broker, its leases and the emulator run on one clock, `SPEEDUP` times real time; every stop the
robot is told to stay in the car at is checked against where the emulated car really stopped.
"""

from __future__ import annotations

import asyncio
import random
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from elevator_adapters.emulator.runner import Emulator
from fleet_tasks import Clock
from robot_agent import procedure as proc
from site_model import load_site

from .broker.harness import emulated_site, make_token, running_broker, wait_for

SITE = load_site(Path(__file__).resolve().parents[1] / "examples/paper-building/site.yaml")
SPEEDUP = 12.0
DRIVE_S = 2.0  # control seconds to drive in or out of the car
HEARTBEAT_S = 2.0  # control seconds between heartbeats
OPEN = 0.3  # door fraction from which the robot's detector says "open"


@dataclass
class RobotLog:
    exits: list[tuple[str, str]] = field(default_factory=list)  # (destination, floor left on)
    # stops it was told to stay in the car at: (destination, floor the car really stopped at)
    stays: list[tuple[str, str | None]] = field(default_factory=list)


class Robot:
    """One robot: the pure procedure, with the emulator's car as its eyes and the REST API."""

    def __init__(self, client: httpx.AsyncClient, emulator: Emulator, clock: Clock) -> None:
        self.client, self.clock = client, clock
        self.sim = emulator.cars["E1"].sim
        self.floor = "2"
        self.driving_until: float | None = None

    def seen(self, procedure: proc.RideProcedure) -> proc.Seen:
        car = self.sim.car
        in_car = procedure.phase in (proc.Phase.entering, proc.Phase.inside)
        door_open = car.door_fraction > OPEN and (in_car or car.level_floor == self.floor)
        arrived = self.driving_until is not None and self.clock.now() >= self.driving_until
        if arrived:
            self.driving_until = None
        return proc.Seen(door_open=door_open, arrived=arrived)

    async def ride(self, *, crid: str, destination: str, log: RobotLog) -> str:
        """One ride, as the robot agent does it (paper Tables 2 and 3)."""
        answer = await self.client.post(
            "/api/v1/rides",
            json={
                "client_request_id": crid,
                "origin": self.floor,
                "destination": destination,
                "at_hall": True,
            },
        )
        assert answer.status_code == 201, answer.text
        ride = answer.json()
        procedure, _ = proc.RideProcedure.start(at_hall=True)
        beat = self.clock.now()
        while procedure.phase is not proc.Phase.over:
            await asyncio.sleep(0.02)
            if self.clock.now() - beat >= HEARTBEAT_S:
                beat = self.clock.now()
                await self.client.post("/api/v1/robots/apr-02/heartbeat")
            ride = (await self.client.get(f"/api/v1/rides/{ride['id']}")).json()
            view = proc.RideView(proc.Instruction(ride["instruction"]), ride["state"])
            procedure, output = procedure.step(view, self.seen(procedure))
            if output.actions and isinstance(output.actions[0], proc.DriveTo):
                self.driving_until = self.clock.now() + DRIVE_S
            for report in output.reports:
                ride = await self.report(ride, report, destination, log)
        return ride["state"]

    async def report(self, ride: dict, report: proc.Report, destination: str, log: RobotLog):
        url = f"/api/v1/rides/{ride['id']}"
        car = self.sim.car
        if isinstance(report, proc.ProgressReport):
            if report.progress is proc.Progress.exited:
                self.floor = car.level_floor or "between floors"
                log.exits.append((destination, self.floor))
            answer = await self.client.post(
                f"{url}/progress", json={"progress": report.progress.value}
            )
        else:
            # the ground truth of this stop: the emulated car's last arrival, if level there
            stopped = self.sim.stops[-1][1] if self.sim.stops else None
            truth = stopped if car.level_floor == stopped else None
            answer = await self.client.post(
                f"{url}/observations",
                json={"observation": report.observation.value, "value": report.value},
            )
            told = answer.json()
            if report.observation is proc.ObservationKind.door_opening and (
                told["instruction"] == "stay_in_car"
            ):
                log.stays.append((destination, truth))
        assert answer.status_code == 200, answer.text
        return answer.json()


@pytest.mark.slow
async def test_no_ride_ends_on_the_wrong_floor_although_people_stop_the_car(tmp_path) -> None:
    database_url = f"sqlite+aiosqlite:///{tmp_path / 'e2e.db'}"
    rng = random.Random(7)
    floors = [f.name for f in SITE.floors]
    log = RobotLog()
    async with (
        emulated_site(SITE, seed=3, people_rate=12.0, speedup=SPEEDUP) as (emulator, site),
        running_broker(database_url, site, speedup=SPEEDUP) as broker,
    ):
        admin_token = await make_token(broker.database_url)
        async with broker.client(admin_token) as admin:
            token = (await admin.post("/api/v1/robots", json={"id": "apr-02"})).json()["token"]

            async def connected():
                return (await admin.get("/api/v1/elevators/E1")).json()["health"] == "connected"

            await wait_for(connected)
        states = []
        async with broker.client(token) as client:
            robot = Robot(client, emulator, broker.clock)
            for n in range(5):
                destination = rng.choice([f for f in floors if f != robot.floor])
                states.append(
                    await asyncio.wait_for(
                        robot.ride(crid=f"leg-{n}", destination=destination, log=log),
                        timeout=120,
                    )
                )
    assert states == ["completed"] * 5
    assert len(log.exits) == 5
    assert [floor for _, floor in log.exits] == [dest for dest, _ in log.exits]
    # every stop the robot stayed in at was a real stop of the car, at some floor
    assert all(truth is not None for _, truth in log.stays), log.stays
    # and people did stop the car on the way: the paper's failure case, where it stayed in
    assert any(truth != destination for destination, truth in log.stays), log.stays
