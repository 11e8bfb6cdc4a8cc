"""What the cars' floor estimators learnt survives a restart (issue 8): the `car_models` table,
its migration, the `ModelSaver` worker, and a broker restarted on the same database that
knows its car at once."""

from __future__ import annotations

import asyncio
from datetime import UTC, datetime
from pathlib import Path

import pytest
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.core.config import DispatchConfig
from broker.core.dispatcher import Dispatcher
from broker.core.floors import FloorEstimator
from broker.core.learnt import learnt
from broker.db import (
    create_engine,
    create_sessionmaker,
    current_revision,
    downgrade_database,
    upgrade_database,
)
from broker.elevators.models import ElevatorRow
from broker.elevators.service import CarModel, load_car_models, save_car_models
from broker.workers import ModelSaver
from fleet_tasks import Clock
from site_model import load_site

from ..test_end_to_end import Robot, RobotLog
from .harness import emulated_site, make_token, running_broker, wait_for

SITE = load_site(Path(__file__).resolve().parents[2] / "examples/paper-building/site.yaml")


async def test_models_are_saved_and_replaced(session: AsyncSession) -> None:
    session.add(ElevatorRow(id="E1"))
    await session.flush()
    at = datetime(2026, 12, 16, 8, 30, tzinfo=UTC)
    await save_car_models(session, {"E1": CarModel({"version": 1, "trips": 2}, "2", at)})
    await session.flush()
    assert await load_car_models(session) == {"E1": CarModel({"version": 1, "trips": 2}, "2", at)}
    await save_car_models(session, {"E1": CarModel({"version": 1, "trips": 3}, None, None)})
    await session.flush()
    assert await load_car_models(session) == {
        "E1": CarModel({"version": 1, "trips": 3}, None, None)
    }


async def test_migration_0003_goes_down_and_up_again(empty_database_url: str) -> None:
    await upgrade_database(empty_database_url)
    await downgrade_database(empty_database_url, "0002")
    assert await current_revision(empty_database_url) == "0002"
    await upgrade_database(empty_database_url)
    engine = create_engine(empty_database_url)
    try:
        async with create_sessionmaker(engine)() as session:
            assert await load_car_models(session) == {}
    finally:
        await engine.dispose()


def _dispatcher() -> Dispatcher:
    return Dispatcher(SITE, DispatchConfig(), new_id=lambda: "r")


async def test_the_saver_writes_what_changed_and_keeps_what_failed(
    empty_database_url: str, tmp_path: Path
) -> None:
    await upgrade_database(empty_database_url)
    good = create_engine(empty_database_url)
    bad = create_engine(f"sqlite+aiosqlite:///{tmp_path / 'missing' / 'nowhere.db'}")
    try:
        async with create_sessionmaker(good)() as session:
            session.add(ElevatorRow(id="E1"))
            await session.commit()
        clock = Clock()
        saver = ModelSaver(create_sessionmaker(bad), clock)
        d = _dispatcher()
        e = d.cars["E1"].estimator
        saver.note(d.cars)  # first sight: nothing changed
        await saver.save()
        e.learn(from_floor="0", to_floor="2", elapsed=12.0)
        e.verified("2", clock.now())
        saver.note(d.cars)
        with pytest.raises(Exception):  # noqa: B017  (whatever the database raises)
            await saver.save()
        saver._sessionmaker = create_sessionmaker(good)  # the database is back
        await saver.save()
        reader = ModelSaver(create_sessionmaker(good), clock)
        await reader.load(["E1"])
        stored = reader.loaded["E1"]
        assert stored.learnt == learnt(e)
        assert stored.floor == "2"
        assert stored.verified_at == pytest.approx(e.last_verified[1], abs=1e-3)
        fresh = _dispatcher()
        reader.restore(fresh, now=clock.now())
        assert learnt(fresh.cars["E1"].estimator) == learnt(e)
        assert fresh.cars["E1"].floor.source == "restored"
    finally:
        await good.dispose()
        await bad.dispose()


SPEEDUP = 12.0
LEGS = ("0", "3", "0", "3")  # three floors down and up: each trip the same length
# the broker is told the car is faster than it is (the emulator runs the site file's 1 m/s):
# its timing must be learnt, the case where a restart from nothing costs the most
TOLD = {"speed_mps": 1.6, "accel_mps2": 1.28}


def _told(site):
    elevators = [
        e.model_copy(update={"timing": e.timing.model_copy(update=TOLD)}) for e in site.elevators
    ]
    return site.model_copy(update={"elevators": elevators})


async def _rides(broker, emulator, legs, log: RobotLog, robot_floor: str | None) -> list[int]:
    """The robot rides each leg; returns the `stay_in_car` of each ride's history."""
    admin_token = await make_token(broker.database_url)
    robot_token = await make_token(broker.database_url, robot="apr-02")
    async with broker.client(admin_token) as admin:

        async def connected():
            return (await admin.get("/api/v1/elevators/E1")).json()["health"] == "connected"

        await wait_for(connected)
        stays = []
        async with broker.client(robot_token) as client:
            robot = Robot(client, emulator, broker.clock)
            robot.floor = robot_floor or robot.floor
            for leg in legs:
                crid = f"leg-{len(log.exits)}"
                state = await asyncio.wait_for(
                    robot.ride(crid=crid, destination=leg, log=log), timeout=120
                )
                assert state == "completed"
                rides = (await admin.get("/api/v1/rides", params={"robot_id": "apr-02"})).json()
                ride = next(r for r in rides if r["client_request_id"] == crid)
                history = (await admin.get(f"/api/v1/rides/{ride['id']}")).json()["history"]
                stays.append(sum(1 for h in history if h["event"] == "stay_in_car"))
        return stays


@pytest.mark.slow
async def test_a_restarted_broker_knows_its_car_at_once(empty_database_url: str) -> None:
    log = RobotLog()
    async with emulated_site(SITE, seed=3, people_rate=0.0, speedup=SPEEDUP) as (emulator, site):
        site = _told(site)
        async with running_broker(empty_database_url, site, speedup=SPEEDUP) as broker:
            before = await _rides(broker, emulator, LEGS, log, None)
            taught = broker.app.state.engine.dispatcher.cars["E1"].estimator
            model = learnt(taught)
            assert model["timing"] != learnt(FloorEstimator(
                taught.floors, taught.elevations, speed=taught.speed, accel=taught.accel
            ))["timing"]  # fmt: skip

            async def saved():
                engine = create_engine(empty_database_url)
                try:
                    maker: async_sessionmaker[AsyncSession] = create_sessionmaker(engine)
                    async with maker() as session:
                        rows = await load_car_models(session)
                finally:
                    await engine.dispose()
                return "E1" in rows and rows["E1"].model == model

            await wait_for(saved, within_s=15)
        async with running_broker(empty_database_url, site, speedup=SPEEDUP) as broker:
            restored = broker.app.state.engine.dispatcher.cars["E1"].estimator
            assert learnt(restored) == model
            after = await _rides(broker, emulator, LEGS[:1], log, log.exits[-1][1])
    assert before[0] > 0  # a car not yet known costs probes
    assert after[0] <= before[2], (before, after)  # the same leg, before the restart
    assert [floor for _, floor in log.exits] == [dest for dest, _ in log.exits]
