"""Whole rides: the broker over HTTP, the emulated car and its device over TCP, people calling
the car on the way, and robots that act only on their ride's instruction and on what they see
of the door (the emulator's ground truth stands in for their LIDAR door detector).

This is the paper's experiment (Tables 6-7) with the broker in the middle: there, 2 of 15 rides
ended on the wrong floor because the car stopped for people on the way. Here none may.
"""

from __future__ import annotations

import asyncio
import random
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from elevator_adapters.emulator.runner import Emulator
from site_model import load_site

from .broker.harness import emulated_site, make_token, running_broker, wait_for

SITE = load_site(Path(__file__).resolve().parents[1] / "examples/paper-building/site.yaml")
SPEEDUP = 12.0


@dataclass
class RobotLog:
    exits: list[tuple[str, str]] = field(default_factory=list)  # (destination, floor it left on)
    stays: dict[str, int] = field(default_factory=dict)  # ride -> stops it stayed in the car


async def ride(
    client: httpx.AsyncClient, emulator: Emulator, *, robot: str, crid: str, origin: str,
    destination: str, log: RobotLog,
) -> str:  # fmt: skip
    """One robot's ride, as the robot agent does it (paper Tables 2 and 3)."""
    car = emulator.cars["E1"].car
    answer = await client.post(
        "/api/v1/rides",
        json={
            "client_request_id": crid,
            "origin": origin,
            "destination": destination,
            "at_hall": True,
        },
    )
    assert answer.status_code == 201, answer.text
    ride_id = answer.json()["id"]
    door_was_open = car.door_fraction > 0.3
    inside = False
    while True:
        await asyncio.sleep(0.03)
        state = (await client.get(f"/api/v1/rides/{ride_id}")).json()
        log.stays[ride_id] = sum(1 for t in state["history"] if t["event"] == "stay_in_car")
        door_open = car.door_fraction > 0.3
        match state["instruction"]:
            case "wait_at_hall":
                if door_open and car.level_floor == origin:  # the hall robot sees the door open
                    await client.post(
                        f"/api/v1/rides/{ride_id}/observations",
                        json={"observation": "door_open"},
                    )
            case "enter" if not inside:
                await asyncio.sleep(2.0 / SPEEDUP)
                inside = True
                await client.post(f"/api/v1/rides/{ride_id}/progress", json={"progress": "entered"})
            case "stay_in_car":
                if door_open != door_was_open:  # report what the door detector sees
                    observation = "door_opening" if door_open else "door_closed"
                    await client.post(
                        f"/api/v1/rides/{ride_id}/observations",
                        json={"observation": observation},
                    )
            case "exit":
                log.exits.append((destination, car.level_floor or "between floors"))
                await asyncio.sleep(2.0 / SPEEDUP)
                await client.post(f"/api/v1/rides/{ride_id}/progress", json={"progress": "exited"})
            case "done" | "abort":
                return state["state"]
        door_was_open = door_open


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
        async with broker.client(token) as robot:
            origin = "2"
            for n in range(5):
                destination = rng.choice([f for f in floors if f != origin])
                states.append(
                    await asyncio.wait_for(
                        ride(robot, emulator, robot="apr-02", crid=f"leg-{n}", origin=origin,
                             destination=destination, log=log),
                        timeout=120,
                    )
                )  # fmt: skip
                origin = destination
    assert states == ["completed"] * 5
    assert [floor for _, floor in log.exits] == [dest for dest, _ in log.exits]
    assert len(log.exits) == 5
    # people did stop the car on the way, and the robot stayed in: the paper's failure case
    assert sum(log.stays.values()) > 0
