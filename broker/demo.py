"""``elevator-broker demo`` and ``elevator-broker experiment paper-table6``: the whole system in
one process, in simulated time.

Both start the broker on SQLite (a fresh file in a temporary folder unless ``--database-url``)
with its REST API and its zenoh robot API, the site's cars emulated with their people and
button devices (real TCP between the broker's adapters and the devices), and simulated robots
(`robot_agent.sim_fleet.SimFleet`: each its own zenoh client session, ICP on its floor map,
door detection from its own LIDAR, barometer and IMU), all on one control clock running
``--speedup`` times real time.

- ``demo``: ``--robots N`` robots on seeded patrols across the floors, shown live in the
  terminal (rich) unless ``--headless``; after ``--duration`` simulated seconds, a report
  whose last line is ``key=value`` pairs (`robot_agent.sim_fleet.FleetReport`).
- ``experiment paper-table6``: the 15 rides of the paper's Table 6 in its order, each from
  the hall of E1 on its starting floor (``start_at``, as the paper's robot was placed), with
  people calling the car on the way; the last line is ``entered=E exited=X arrived=A
  total=15`` (arrived: left the car on the planned floor).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import sys
import tempfile
import time
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from broker.config import Settings, get_settings
from fleet_tasks import Clock
from robot_agent.mission import Mission, parse_mission
from robot_agent.sim_fleet import FleetReport, RobotSetup, SimFleet, patrol
from site_model import CommandError, Site, SiteFileError, TcpAdapterSpec, load_site

__all__ = ["PAPER_TABLE6", "demo_site", "register", "table6_missions"]

log = logging.getLogger(__name__)
EXAMPLE_SITE = Path(__file__).resolve().parents[1] / "examples/paper-building/site.yaml"
# Palacín et al. 2023, Table 6: (starting floor, destination floor) of the 15 experiments
PAPER_TABLE6 = (
    ("2", "1"), ("1", "2"), ("2", "3"), ("3", "-1"), ("0", "2"), ("2", "0"), ("0", "3"),
    ("1", "0"), ("0", "3"), ("2", "-1"), ("-1", "0"), ("0", "2"), ("2", "1"), ("1", "3"),
    ("3", "2"),
)  # fmt: skip


def register(subparsers: Any) -> None:
    demo = subparsers.add_parser(
        "demo", help="the whole system in one process: broker, emulated cars, simulated robots"
    )
    _common(demo)
    demo.add_argument("--robots", type=int, default=3, help="simulated robots (default 3)")
    demo.add_argument(
        "--duration", type=float, default=1800.0, help="simulated seconds (default 1800)"
    )
    demo.add_argument("--headless", action="store_true", help="no live view, only the report")
    demo.add_argument("--port", type=int, default=8000, help="the broker's HTTP port")
    demo.set_defaults(func=_demo)

    experiment = subparsers.add_parser("experiment", help="replay an experiment in simulation")
    experiment.add_argument("name", choices=["paper-table6"], help="which experiment")
    _common(experiment)
    experiment.set_defaults(func=_experiment)


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--site", type=Path, help="site file (default: the paper building)")
    parser.add_argument("--seed", type=int, default=1, help="seed of people and robots")
    parser.add_argument("--speedup", type=float, default=8.0, help="simulated / real time")
    parser.add_argument("--people-rate", type=float, help="people calling each car per minute")
    parser.add_argument("--database-url", help="default: SQLite in a temporary folder")
    parser.add_argument(
        "--zenoh-listen", default="tcp/127.0.0.1:7447", help="the broker's zenoh endpoint"
    )


def demo_site(site: Site) -> Site:
    """The paper building for a fleet: E2 gets a button device too, so that robots share
    two cars."""
    elevators = []
    for spec in site.elevators:
        if spec.adapter.type == "none":
            adapter = TcpAdapterSpec(type="tcp", host="127.0.0.1", port=7102)
            spec = spec.model_copy(update={"adapter": adapter, "feedback": False})
        elevators.append(spec)
    return site.model_copy(update={"elevators": elevators})


def _site(args: argparse.Namespace) -> Site:
    try:
        return load_site(args.site or EXAMPLE_SITE)
    except SiteFileError as exc:
        raise CommandError(str(exc)) from exc


def _logging() -> None:
    logging.basicConfig(
        level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )


def _demo(args: argparse.Namespace) -> int:
    _logging()
    if not 1 <= args.robots <= 50:
        raise CommandError(f"--robots must be 1..50, not {args.robots}")
    if not args.duration > 0:
        raise CommandError(f"--duration must be > 0 simulated seconds, not {args.duration}")
    site = demo_site(_site(args)) if args.site is None else _site(args)
    robots: list[tuple[str, tuple[Mission, ...]]] = [
        (f"amr-{i + 1}", (patrol(site, f"amr-{i + 1}", seed=args.seed * 100 + i),))
        for i in range(args.robots)
    ]
    people = 1.0 if args.people_rate is None else args.people_rate
    report = asyncio.run(_run(args, site, robots, people, args.duration, not args.headless))
    print(f"\n{report.line(sim_s=f'{args.duration:g}', seed=args.seed)}")
    return 0


def table6_missions(site: Site, elevator_id: str = "E1") -> tuple[Mission, ...]:
    """The 15 rides of Table 6, one mission each: placed at the hall of `elevator_id` on the
    starting floor (``start_at``, as the paper's robot was), ``goto_floor`` the destination."""
    hall = site.elevator(elevator_id).outside_waypoint
    return tuple(
        parse_mission(
            {
                "format": "fleet-elevator-broker/mission",
                "version": 1,
                "steps": [
                    {"start_at": {"floor": origin, "waypoint": hall}},
                    {"goto_floor": destination},
                ],
            },
            site,
            where=f"paper Table 6, experiment {n}",
        )
        for n, (origin, destination) in enumerate(PAPER_TABLE6, start=1)
    )


def _experiment(args: argparse.Namespace) -> int:
    _logging()
    site = _site(args)  # the paper's building: robots can take E1 only
    # people calling the car at about the rate that stopped it on the way in 2 of 15 rides
    people = 0.6 if args.people_rate is None else args.people_rate
    robots = [("apr-02", table6_missions(site))]
    report = asyncio.run(_run(args, site, robots, people, None, False))
    print(report.line(seed=args.seed), file=sys.stderr)
    total = len(PAPER_TABLE6)
    print(f"entered={report.entered} exited={report.exited} arrived={report.arrived} total={total}")
    return 0


async def _run(
    args: argparse.Namespace,
    site: Site,
    robots: list[tuple[str, tuple[Mission, ...]]],
    people_rate: float,
    duration_s: float | None,
    live: bool,
) -> FleetReport:
    from broker.app import create_app
    from broker.auth.service import create_credential, create_robot_credential
    from broker.db import create_engine, create_sessionmaker, upgrade_database
    from broker.robot_api.transport import ZenohUnavailable, open_session
    from elevator_adapters.emulator.runner import Emulator
    from elevator_adapters.exceptions import EmulatorError

    with tempfile.TemporaryDirectory(prefix="fleet-demo-") as tmp:
        url = args.database_url or f"sqlite+aiosqlite:///{Path(tmp) / 'broker.db'}"
        settings = _settings(args, url)
        await upgrade_database(url)
        db = create_engine(url)
        tokens = {}
        async with create_sessionmaker(db)() as session:
            for robot_id, _ in robots:
                _, tokens[robot_id] = await create_robot_credential(session, robot_id=robot_id)
            # the dashboard's login for this run (its database is gone when the demo ends)
            _, operator = await create_credential(
                session, kind="operator", subject="demo", role="operator"
            )
            await session.commit()
        await db.dispose()
        clock = Clock(speedup=args.speedup)
        try:
            zenoh_session = open_session(settings.zenoh)
        except ZenohUnavailable as exc:
            raise CommandError(str(exc)) from exc
        setups = [
            RobotSetup(robot_id, tokens[robot_id], missions, seed=args.seed * 1000 + n)
            for n, (robot_id, missions) in enumerate(robots)
        ]
        # the devices are emulated in this process: on free ports, whatever the site says
        emulator = Emulator(
            site, seed=args.seed, people_rate=people_rate, speedup=args.speedup,
            zenoh_session=zenoh_session, bind_port_override=0,
        )  # fmt: skip
        try:
            async with emulator:
                app = create_app(
                    settings, emulator.bound_site(), clock=clock, zenoh_session=zenoh_session
                )
                async with _served(app, getattr(args, "port", 0)) as port:
                    print(
                        f"dashboard: http://127.0.0.1:{port}/ (operator token {operator})",
                        file=sys.stderr,
                    )
                    return await _fleet(site, setups, settings, clock, duration_s, live)
        except EmulatorError as exc:
            raise CommandError(f"cannot emulate the elevators: {exc}") from exc
        finally:
            zenoh_session.close()


def _settings(args: argparse.Namespace, url: str) -> Settings:
    settings = get_settings()
    return settings.model_copy(
        update={
            "database": settings.database.model_copy(update={"url": url}),
            "zenoh": settings.zenoh.model_copy(
                update={"enabled": True, "mode": "peer", "listen": [args.zenoh_listen]}
            ),
        }
    )


@contextlib.asynccontextmanager
async def _served(app: Any, port: int) -> AsyncIterator[int]:
    """The app served by uvicorn (its lifespan starts the engine and the robot API); yields
    the port it listens on (`port`, or a free one for 0)."""
    import uvicorn

    from broker.app import Server  # ends the event streams (a dashboard's) when it stops

    config = uvicorn.Config(
        app, host="127.0.0.1", port=port, log_level="warning", loop="asyncio", lifespan="on"
    )
    server = Server(config)
    task = asyncio.create_task(server.serve(), name="uvicorn")
    while not server.started:
        if task.done():
            task.result()
            raise CommandError(f"the broker did not start on port {port}")
        await asyncio.sleep(0.02)
    try:
        yield server.servers[0].sockets[0].getsockname()[1] if server.servers else port
    finally:
        server.should_exit = True
        await task


async def _fleet(
    site: Site,
    setups: list[RobotSetup],
    settings: Settings,
    clock: Clock,
    duration_s: float | None,
    live: bool,
) -> FleetReport:
    fleet = SimFleet(site, setups, connect=list(settings.zenoh.listen), clock=clock)
    started = time.monotonic()
    try:
        await fleet.start()
        run = asyncio.create_task(fleet.run(duration_s))
        if live:
            await _show(fleet, run, clock, duration_s)
        report = await run
    finally:
        await fleet.aclose()
    log.info("simulated in %.0f s of real time", time.monotonic() - started)
    return report


async def _show(
    fleet: SimFleet, run: asyncio.Task[FleetReport], clock: Clock, duration_s: float | None
) -> None:
    """The robots and the counts, refreshed twice a second, until the run ends."""
    from rich.console import Group
    from rich.live import Live
    from rich.table import Table

    begun = clock.now()

    def view() -> Group:
        report = fleet.report()
        title = f"t = {clock.now() - begun:.0f} s" + (f" of {duration_s:g}" if duration_s else "")
        robots = Table(title=f"fleet demo, {title} (simulated)")
        for column in ("robot", "floor", "doing"):
            robots.add_column(column)
        for robot_id, floor, doing in fleet.status():
            robots.add_row(robot_id, floor, doing)
        cars = Table(title="cars (the emulator's truth)")
        for column in ("car", "floor", "door open", "people"):
            cars.add_column(column)
        for car_id, truth in sorted(fleet.truths.items()):
            moving = f"moving {truth.direction}" if truth.moving else "-"
            door = f"{100 * truth.door_fraction:.0f} %"
            cars.add_row(car_id, truth.floor or moving, door, str(truth.load))
        counts = f"rides {report.rides}, completed {report.completed}, wrong floor "
        counts += f"{report.wrong_floor}, stuck {report.stuck}, stayed in {report.stays}"
        return Group(robots, cars, counts)

    with Live(view(), refresh_per_second=2, transient=False) as shown:
        while not run.done():
            await asyncio.sleep(0.5)
            shown.update(view())
