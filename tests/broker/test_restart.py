"""Kill the broker (SIGKILL) in the middle of rides, start it again, find every ride intact.

The broker runs as the real `elevator-broker serve` process; the emulated car and its device
run in the test, over real TCP. When the broker dies the device drops its held door button
(device-side safety); the restarted broker must hold it again for the robot still boarding.
"""

from __future__ import annotations

import asyncio
import os
import signal
import sys
from pathlib import Path

import httpx
import pytest
import yaml

from broker.db import upgrade_database
from site_model import load_site

from .harness import emulated_site, free_port, make_token, wait_for

SITE = load_site(Path(__file__).resolve().parents[2] / "examples/paper-building/site.yaml")


async def start_broker(
    site_file: Path, database_url: str, port: int, *options: str
) -> asyncio.subprocess.Process:
    env = {**os.environ, "BROKER_LEASES__TTL_S": "120", "BROKER_ZENOH__ENABLED": "false"}
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "broker.cli", "serve", "--site", str(site_file),
        "--database-url", database_url, "--port", str(port), *options,
        env=env, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL,
    )  # fmt: skip

    async def ready():
        try:
            async with httpx.AsyncClient() as client:
                return (await client.get(f"http://127.0.0.1:{port}/readyz")).status_code == 200
        except httpx.TransportError:
            return False

    await wait_for(ready, within_s=30.0)
    return process


@pytest.mark.slow
async def test_a_killed_broker_resumes_every_ride(empty_database_url, tmp_path) -> None:
    await upgrade_database(empty_database_url)
    admin_token = await make_token(empty_database_url)
    async with emulated_site(SITE) as (emulator, site):
        site_file = tmp_path / "site.yaml"
        site_file.write_text(yaml.safe_dump(site.model_dump(mode="json", exclude={"base_dir"})))
        port = free_port()
        base = f"http://127.0.0.1:{port}"
        process = await start_broker(site_file, empty_database_url, port)
        try:
            async with httpx.AsyncClient(
                base_url=base, headers={"Authorization": f"Bearer {admin_token}"}
            ) as admin:
                tokens = {}
                for robot in ("boarder", "waiter"):
                    answer = await admin.post("/api/v1/robots", json={"id": robot})
                    tokens[robot] = answer.json()["token"]
                await wait_for(lambda: _health(admin, "connected"))
                boarder = httpx.AsyncClient(
                    base_url=base, headers={"Authorization": f"Bearer {tokens['boarder']}"}
                )
                waiter = httpx.AsyncClient(
                    base_url=base, headers={"Authorization": f"Bearer {tokens['waiter']}"}
                )
                async with boarder, waiter:
                    ride = (
                        await boarder.post(
                            "/api/v1/rides",
                            json={
                                "client_request_id": "b",
                                "origin": "0",
                                "destination": "2",
                                "at_hall": True,
                            },
                        )
                    ).json()
                    queued = (
                        await waiter.post(
                            "/api/v1/rides",
                            json={"client_request_id": "w", "origin": "3", "destination": "1"},
                        )
                    ).json()
                    car = emulator.cars["E1"].car
                    # the robot in the hall of floor 0 sees the door open and says so
                    await wait_for(
                        lambda: _true(car.level_floor == "0" and car.door_fraction > 0.3),
                        within_s=30,
                    )
                    answer = await boarder.post(
                        f"/api/v1/rides/{ride['id']}/observations",
                        json={"observation": "door_opening"},
                    )
                    assert answer.json()["state"] == "boarding"
                    await wait_for(lambda: _true(emulator.cars["E1"].device.held))
                    before = {
                        r: (await admin.get(f"/api/v1/rides/{r}")).json()
                        for r in (ride["id"], queued["id"])
                    }

                    process.send_signal(signal.SIGKILL)
                    await process.wait()
                    # the device lets go of the door of a dead connection
                    await wait_for(lambda: _true(not emulator.cars["E1"].device.held), within_s=15)

                    process = await start_broker(site_file, empty_database_url, port)
                    await wait_for(lambda: _health(admin, "connected"))
                    after = {r: (await admin.get(f"/api/v1/rides/{r}")).json() for r in before}
                    for ride_id, old in before.items():
                        new = after[ride_id]
                        assert new["state"] == old["state"]
                        assert new["history"][: len(old["history"])] == old["history"]
                    # the door is held again for the robot that was boarding
                    await wait_for(lambda: _true(emulator.cars["E1"].device.held), within_s=15)
                    answer = await boarder.post(
                        f"/api/v1/rides/{ride['id']}/progress", json={"progress": "entered"}
                    )
                    assert answer.status_code == 200
                    assert answer.json()["state"] == "riding"
        finally:
            if process.returncode is None:
                process.terminate()
                await process.wait()


async def _health(admin: httpx.AsyncClient, health: str) -> bool:
    answer = await admin.get("/api/v1/elevators/E1")
    return answer.status_code == 200 and answer.json()["health"] == health


async def _true(value):
    return value


async def test_serve_with_its_cars_emulated_calls_the_car_as_the_readme_says(
    empty_database_url, tmp_path
) -> None:
    """The README's first command: `serve --emulate`, a robot's ride `car_called` on E1."""
    await upgrade_database(empty_database_url)
    admin_token = await make_token(empty_database_url)
    spec = SITE.elevator("E1")
    adapter = spec.adapter.model_copy(update={"port": free_port()})
    elevators = [
        spec.model_copy(update={"adapter": adapter}) if e.id == "E1" else e for e in SITE.elevators
    ]
    site = SITE.model_copy(update={"elevators": elevators})
    site_file = tmp_path / "site.yaml"
    site_file.write_text(yaml.safe_dump(site.model_dump(mode="json", exclude={"base_dir"})))
    port = free_port()
    process = await start_broker(site_file, empty_database_url, port, "--emulate")
    try:
        base = f"http://127.0.0.1:{port}"
        async with httpx.AsyncClient(
            base_url=base, headers={"Authorization": f"Bearer {admin_token}"}
        ) as admin:
            token = (await admin.post("/api/v1/robots", json={"id": "amr-1"})).json()["token"]
            await wait_for(lambda: _health(admin, "connected"))
            async with httpx.AsyncClient(
                base_url=base, headers={"Authorization": f"Bearer {token}"}
            ) as robot:
                body = {"client_request_id": "demo-1", "origin": "2", "destination": "0",
                        "at_hall": True}  # fmt: skip
                ride = (await robot.post("/api/v1/rides", json=body)).json()
        assert (ride["state"], ride["elevator_id"]) == ("car_called", "E1")
    finally:
        process.terminate()
        await process.wait()
