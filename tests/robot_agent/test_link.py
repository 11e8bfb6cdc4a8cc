"""`BrokerLink` against a real broker over zenoh on loopback (multicast scouting off, free
ports), its cars emulated over real TCP: a ride asked for, followed by its publications in
order; twenty robots asking at once from one process; a broker restarted mid-ride; the ground
truth that `serve --emulate` publishes on the broker's session."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import sys
from datetime import UTC, datetime
from pathlib import Path

import pytest
import yaml
from sqlalchemy import select

from broker.audit.models import AuditRow
from broker.db import create_engine, create_sessionmaker
from robot_agent.link import BrokerError, BrokerLink, BrokerUnreachable, RideInfo
from robot_agent.procedure import Instruction, ObservationKind, Progress
from site_model import keys, load_site
from tests.broker.harness import (
    emulated_site,
    free_port,
    make_token,
    running_broker,
    wait_for,
    zenoh_on_free_port,
)

SITE = load_site(Path(__file__).resolve().parents[2] / "examples/paper-building/site.yaml")


@pytest.fixture
async def broker(empty_database_url):
    async with (
        emulated_site(SITE) as (emulator, site),
        running_broker(empty_database_url, site, zenoh=zenoh_on_free_port()) as running,
    ):
        running.emulator = emulator
        yield running


async def open_link(broker, robot_id: str, token: str | None = None) -> BrokerLink:
    token = token or await make_token(broker.database_url, robot=robot_id)
    return await BrokerLink.open(
        SITE.name, token, connect=[broker.zenoh_endpoint], robot_id=robot_id, timeout_s=10.0
    )


async def next_until(feed, predicate, within_s: float = 30.0) -> list:
    """Items of `feed` up to the first that satisfies `predicate` (included)."""
    seen = []
    async with asyncio.timeout(within_s):
        async for item in feed:
            seen.append(item)
            if predicate(item):
                return seen
    raise AssertionError(f"the feed ended without it: {seen}")


async def test_a_robot_asks_boards_and_reads_its_ride_in_order(broker) -> None:
    link = await open_link(broker, "amr-1")
    try:
        rides, cars = link.rides(), link.elevators(["E1"])
        ride, created = await link.request_ride("r-1", origin="0", destination="2")
        assert created and ride.robot_id == "amr-1" and ride.state == "queued"
        assert ride.instruction is Instruction.go_to_hall and ride.history is None
        again, created = await link.request_ride("r-1", origin="0", destination="2")
        assert (again.id, created) == (ride.id, False)
        assert (await link.heartbeat()) > datetime.now(UTC)

        ride = await link.progress(ride.id, Progress.at_hall)
        assert ride.state in {"assigned", "car_called"} and ride.elevator_id == "E1"
        assert ride.instruction is Instruction.wait_at_hall
        car = broker.emulator.cars["E1"].car  # the robot's door detector, in the hall of 0
        await wait_for(
            lambda: _true(car.level_floor == "0" and car.door_fraction > 0.3), within_s=30
        )
        ride = await link.observe(ride.id, ObservationKind.door_opening)
        assert (ride.state, ride.instruction) == ("boarding", Instruction.enter)
        ride = await link.progress(ride.id, Progress.entered)
        assert (ride.state, ride.instruction) == ("riding", Instruction.stay_in_car)

        published = await next_until(rides, lambda r: r.state == "riding")
        history = (await link.ride(ride.id)).history
        assert history is not None and history[0].to_state == "requested"
        # every publication is a step of the history, in the history's order, none missed at
        # the steps the robot caused
        steps = [(t.at, t.to_state) for t in history]
        where = [steps.index((p.updated_at, p.state)) for p in published]
        assert where == sorted(set(where)), (where, steps)
        assert {"queued", "boarding", "riding"} <= {p.state for p in published}
        assert {p.id for p in published} == {ride.id}
        seen = await next_until(cars, lambda c: ride.id in c.riders)
        assert all(c.id == "E1" for c in seen) and rides.dropped == 0
    finally:
        await link.aclose()


async def test_twenty_robots_asking_at_once_over_zenoh_all_get_their_ride(broker) -> None:
    robots = [f"amr-{i}" for i in range(20)]
    tokens = [await make_token(broker.database_url, robot=r) for r in robots]
    links = await asyncio.gather(
        *(open_link(broker, r, t) for r, t in zip(robots, tokens, strict=True))
    )
    try:
        asked = await asyncio.gather(
            *(link.request_ride("go", origin="0", destination="3") for link in links)
        )
        assert all(created for _, created in asked)
        assert [ride.robot_id for ride, _ in asked] == robots
        assert len({ride.id for ride, _ in asked}) == 20
        resent = await asyncio.gather(*(links[0].request_ride("go", "0", "3") for _ in range(5)))
        assert {(r.id, created) for r, created in resent} == {(asked[0][0].id, False)}
    finally:
        await asyncio.gather(*(link.aclose() for link in links))


async def test_a_restarted_broker_is_found_again_with_the_ride(tmp_path) -> None:
    database_url = f"sqlite+aiosqlite:///{tmp_path / 'broker.db'}"
    zenoh = zenoh_on_free_port()
    async with emulated_site(SITE) as (_, site):
        async with running_broker(database_url, site, zenoh=zenoh) as first:
            link = await open_link(first, "amr-1")
            rides = link.rides()
            ride, _ = await link.request_ride("before", origin="3", destination="0")
        try:
            with pytest.raises(BrokerUnreachable):
                await link.ride(ride.id)  # nobody answers while the broker is down
            async with running_broker(database_url, site, zenoh=zenoh, migrate=False):

                async def read_back() -> RideInfo | None:
                    try:
                        return await link.ride(ride.id)
                    except BrokerUnreachable:
                        return None  # the link's session is reconnecting

                back = await wait_for(read_back, within_s=30)
                assert (back.id, back.state, back.origin) == (ride.id, "queued", "3")
                again, created = await link.request_ride("before", origin="3", destination="0")
                assert (again.id, created) == (ride.id, False)
                moved = await link.progress(ride.id, Progress.at_hall)
                assert moved.robot_at_hall
                published = await next_until(rides, lambda r: r.robot_at_hall)
                assert published[-1].id == ride.id  # the subscription survived the restart
        finally:
            await link.aclose()


async def test_serve_emulate_publishes_the_cars_truth_on_the_brokers_session(
    empty_database_url, tmp_path
) -> None:
    from broker.db import upgrade_database

    await upgrade_database(empty_database_url)
    token = await make_token(empty_database_url, robot="sim-1")
    spec = SITE.elevators[0]
    device = spec.adapter.model_copy(update={"port": free_port()})
    site = SITE.model_copy(update={"elevators": [spec.model_copy(update={"adapter": device})]})
    site_file = tmp_path / "site.yaml"
    site_file.write_text(yaml.safe_dump(site.model_dump(mode="json", exclude={"base_dir"})))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "BROKER_ZENOH__LISTEN": f'["{endpoint}"]'}
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "broker.cli", "serve", "--site", str(site_file), "--emulate",
        "--database-url", empty_database_url, "--port", str(free_port()),
        env=env, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL,
    )  # fmt: skip
    try:

        async def link_up() -> BrokerLink | None:
            try:
                return await BrokerLink.open(
                    SITE.name, token, connect=[endpoint], robot_id="sim-1", timeout_s=5.0
                )
            except BrokerUnreachable:
                return None  # not listening yet

        link = await wait_for(link_up, within_s=30, every=0.2)
        try:
            async with link.truth(["E1"]) as truth:
                first = await next_until(truth, lambda t: True)
            assert first[0].elevator_id == "E1" and first[0].floor in site.elevators[0].floors
            assert 0.0 <= first[0].door_fraction <= 1.0
        finally:
            await link.aclose()
    finally:
        process.send_signal(signal.SIGTERM)
        await process.wait()


async def _true(value: bool) -> bool:
    return value


async def test_an_alert_reaches_the_operators_and_the_audit_log(broker) -> None:
    link = await open_link(broker, "amr-7")
    other = await open_link(broker, "amr-8")
    bus = broker.app.state.bus
    first = bus.last_id
    try:
        await link.alert("no exit after 600 s in the car", ride_id="r-42")
        with pytest.raises(BrokerError) as refused:  # a robot alerts for itself only
            await other._query(keys.alert_key(SITE.name, "amr-7"), {"message": "not me"})
        assert refused.value.code == "forbidden"
        with pytest.raises(BrokerError) as empty:
            await link.alert("")
        assert empty.value.code == "invalid_request"
    finally:
        await link.aclose()
        await other.aclose()
    alerts = [json.loads(e.data.json) for e in bus.since(first) if e.kind == "alert"]  # as shown
    assert [(a["robot_id"], a["message"], a["ride_id"]) for a in alerts] == [
        ("amr-7", "no exit after 600 s in the car", "r-42")
    ]
    db = create_engine(broker.database_url)
    try:
        async with create_sessionmaker(db)() as session:
            query = select(AuditRow.actor, AuditRow.target).where(AuditRow.action == "robot.alert")
            logged = [tuple(row) for row in (await session.execute(query)).all()]
    finally:
        await db.dispose()
    assert logged == [("robot:amr-7", "robot:amr-7")]
