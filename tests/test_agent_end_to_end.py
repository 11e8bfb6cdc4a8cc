"""The loop robot -> broker -> car -> robot, with nothing mocked: simulated robots running the
agent (`robot_agent.sim_fleet`: their own ICP on the floor maps, door and crowding from their
own LIDAR, barometer and IMU) talk to a real broker over real zenoh on loopback; the broker
drives the emulated cars over real TCP; the emulator publishes the cars' truth on zenoh,
which the robots see only through their simulated sensors.

Scenarios of the issue: people stop the car on the way and the robot still leaves on its
floor; two robots share the one car robots can take; a robot that dies mid-ride has its
lease expire and the car freed; fire mode lets the riders out at the next floor; the broker
restarted mid-ride is survived by the agent.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import pytest

from broker.core.car import Mode
from broker.robot_api.transport import open_session
from elevator_adapters.emulator.car import Direction
from robot_agent.agent import Bounds
from robot_agent.mission import Mission, parse_mission
from robot_agent.sim_fleet import RobotSetup, SimFleet
from robot_agent.sim_robot import SimBuilding
from site_model import Site, load_site
from tests.broker.harness import (
    emulated_site,
    make_token,
    running_broker,
    wait_for,
    zenoh_on_free_port,
)

pytestmark = pytest.mark.slow

SITE = load_site(Path(__file__).resolve().parents[1] / "examples/paper-building/site.yaml")
SPEEDUP = 6.0
BOUNDS = Bounds(car_wait_s=240, ride_s=300)


@pytest.fixture(scope="module")
def building(tmp_path_factory: pytest.TempPathFactory) -> SimBuilding:
    """The floor maps and grids, built once for the module, and the kernels compiled."""
    built = SimBuilding(SITE, cache_dir=str(tmp_path_factory.mktemp("maps")))
    built.warm_up()
    return built


def ride(origin: str, destination: str, *, robot: str = "amr-1") -> Mission:
    raw = {
        "format": "fleet-elevator-broker/mission",
        "version": 1,
        "robot": robot,
        "steps": [
            {"start_at": {"floor": origin, "waypoint": "WP-E1"}},
            {"goto_floor": destination},
        ],
    }
    return parse_mission(raw, SITE)


class World:
    """A broker with zenoh, the emulated cars publishing their truth, and a way to add robots."""

    def __init__(self, emulator: Any, site: Site, broker: Any, building: SimBuilding) -> None:
        self.emulator, self.site, self.broker, self.building = emulator, site, broker, building
        self.fleets: list[SimFleet] = []

    async def fleet(self, *robots: tuple[str, Mission], bounds: Bounds = BOUNDS) -> SimFleet:
        setups = [
            RobotSetup(rid, await make_token(self.broker.database_url, robot=rid), (m,), seed=n)
            for n, (rid, m) in enumerate(robots)
        ]
        fleet = SimFleet(
            self.site, setups, connect=[self.broker.zenoh_endpoint], clock=self.broker.clock,
            bounds=bounds, building=self.building,
        )  # fmt: skip
        self.fleets.append(fleet)
        await fleet.start()
        return fleet

    @property
    def car(self) -> Any:
        return self.emulator.cars["E1"].car


@asynccontextmanager
async def world(
    database_url: str, building: SimBuilding, *, lease_ttl_s: float = 30.0
) -> AsyncIterator[World]:
    zenoh = zenoh_on_free_port()
    session = open_session(zenoh)
    try:
        async with (
            emulated_site(SITE, speedup=SPEEDUP, zenoh_session=session) as (emulator, site),
            running_broker(
                database_url, site, speedup=SPEEDUP, zenoh=zenoh, zenoh_session=session,
                lease_ttl_s=lease_ttl_s,
            ) as broker,
        ):  # fmt: skip
            w = World(emulator, site, broker, building)
            try:
                yield w
            finally:
                for fleet in w.fleets:
                    await fleet.aclose()
    finally:
        session.close()


async def until(predicate, within_s: float = 120.0) -> None:
    async def check() -> bool:
        return bool(predicate())

    await wait_for(check, within_s=within_s, every=0.05)


async def riding(w: World, origin: str, destination: str) -> tuple[SimFleet, Any, Any]:
    """One robot asking from `origin` to `destination`: its fleet, its run (a task) and its
    body, once it is in the car and the car moves."""
    fleet = await w.fleet(("amr-1", ride(origin, destination)))
    run = asyncio.create_task(fleet.run(900))
    body = fleet.robots[0].body
    await until(lambda: body.in_car == "E1" and w.car.moving)
    return fleet, run, body


async def test_people_stop_the_car_on_the_way_and_the_robot_leaves_on_its_floor(
    empty_database_url, building
) -> None:
    async with world(empty_database_url, building) as w:
        fleet, run, body = await riding(w, "0", "3")
        w.car.press_hall_call("2", Direction.UP)  # somebody waiting on 2, going up
        report = await run
    outcomes = [o for leg in fleet.robots[0].runner.results for o in leg.rides]
    assert (report.rides, report.completed, report.arrived, report.wrong_floor) == (
        1, 1, 1, 0
    ), outcomes  # fmt: skip
    assert report.stays >= 1, "the car stopped at 2 with the robot told to stay in"
    assert [(e.floor, e.believed) for e in body.exits] == [("3", "3")]
    assert report.stuck == 0 and fleet.robots[0].agent.alerts == []


async def test_two_robots_share_the_one_car(empty_database_url, building) -> None:
    async with world(empty_database_url, building) as w:
        fleet = await w.fleet(
            ("amr-1", ride("0", "3", robot="amr-1")), ("amr-2", ride("2", "-1", robot="amr-2"))
        )
        report = await fleet.run(1500)
    assert (report.rides, report.completed, report.arrived, report.wrong_floor) == (2, 2, 2, 0)
    assert sorted(e.floor for r in fleet.robots for e in r.body.exits) == ["-1", "3"]
    assert report.missions_done == 2 and report.stuck == 0


async def test_a_robot_dying_mid_ride_has_its_lease_expire_and_the_car_freed(
    empty_database_url, building
) -> None:
    async with world(empty_database_url, building, lease_ttl_s=8.0) as w:
        fleet = await w.fleet(("amr-1", ride("0", "3")))
        run = asyncio.create_task(fleet.run(900))
        robot = fleet.robots[0]
        await until(lambda: robot.body.in_car == "E1")
        ride_id = robot.agent.ride_id
        run.cancel()  # the robot dies: no more reports, heartbeats or queries
        await fleet.aclose()
        w.fleets.remove(fleet)
        engine = w.broker.app.state.engine

        async def expired() -> bool:
            r = await engine.ride(ride_id)
            return r is not None and r.state.value == "expired"

        await wait_for(expired, within_s=30)
        await until(lambda: not engine.car("E1").riders, within_s=30)
        # the car serves the next robot
        other = await w.fleet(("amr-2", ride("1", "2", robot="amr-2")))
        report = await other.run(900)
    assert (report.completed, report.arrived, report.wrong_floor) == (1, 1, 0)


async def test_fire_mode_sends_the_rider_out_at_the_next_floor(
    empty_database_url, building
) -> None:
    async with world(empty_database_url, building) as w:
        _, run, body = await riding(w, "-1", "3")
        engine = w.broker.app.state.engine
        await engine.set_mode(elevator_id="E1", mode=Mode.fire, reason="drill", actor="test")
        await until(lambda: bool(body.exits), within_s=120)
        run.cancel()
        exit_ = body.exits[0]
    assert exit_.floor == exit_.believed, "let out where the broker said, verified"
    assert exit_.floor not in ("-1", "3"), "at the next floor, not at the destination"


async def test_the_agent_survives_a_broker_restart_mid_ride(tmp_path, building) -> None:
    database_url = f"sqlite+aiosqlite:///{tmp_path / 'broker.db'}"
    zenoh = zenoh_on_free_port()
    session = open_session(zenoh)
    fleet: SimFleet | None = None
    try:
        async with emulated_site(SITE, speedup=SPEEDUP, zenoh_session=session) as (emulator, site):
            options = dict(speedup=SPEEDUP, zenoh=zenoh, zenoh_session=session)
            async with running_broker(database_url, site, **options) as broker:
                w = World(emulator, site, broker, building)
                fleet = await w.fleet(("amr-1", ride("0", "2")))
                run = asyncio.create_task(fleet.run(1200))
                await until(lambda: fleet.robots[0].body.in_car == "E1")
            await asyncio.sleep(1.0)  # no broker: the robot's queries go unanswered
            async with running_broker(database_url, site, migrate=False, **options):
                report = await asyncio.wait_for(run, 300)
    finally:
        if fleet is not None:
            await fleet.aclose()
        session.close()
    assert (report.completed, report.arrived, report.wrong_floor) == (1, 1, 0)


async def test_a_car_that_never_comes_is_given_up_after_its_bound(
    empty_database_url, building
) -> None:
    async with world(empty_database_url, building) as w:
        engine = w.broker.app.state.engine
        await engine.set_mode(elevator_id="E1", mode=Mode.operator_hold, reason="held", actor="t")
        first = w.broker.app.state.bus.last_id
        fleet = await w.fleet(("amr-1", ride("0", "2")), bounds=Bounds(car_wait_s=30))
        report = await fleet.run(900)
        agent = fleet.robots[0].agent
        outcomes = [o for leg in fleet.robots[0].runner.results for o in leg.rides]
        rides = [await engine.ride(o.ride_id) for o in outcomes]
        bus = w.broker.app.state.bus
        # the history keeps each event as the API shows it
        alerts = [e.data.json for e in bus.since(first) if e.kind == "alert"]
        to_operators = [json.loads(view)["message"] for view in alerts]
    assert report.completed == 0 and report.missions_done == 0 and report.stuck == 0
    assert len(outcomes) == 3, "asked three times, each given up"
    assert all(o.reason == "no car in 30 s" for o in outcomes), outcomes
    assert all(r is not None and r.state.value == "cancelled" for r in rides)
    assert any("mission stopped" in a for a in agent.alerts)
    assert to_operators == agent.alerts, "every alert reached the broker's event stream"
