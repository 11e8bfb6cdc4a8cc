"""`elevator-broker maps ...` and `elevator-broker evaluate ...`: the perception tools.

- ``maps build --site FILE [--resolution M]``: every floor's point-cloud map, generated from
  its geometry file by a simulated survey (scans along the geometry's ``survey_path``, doors
  open, registered at the survey's poses, voxel-filtered) and written where the site file says.
- ``evaluate door --site FILE --out DIR``: the paper's Sections 4.1/4.2 in simulation.
- ``evaluate radish --log FILE [--scans N] --out DIR``: ICP on a real CARMEN log.
- ``agent run --site FILE --robot ID --token T --connect ENDPOINT --mission FILE``: one robot
  running its mission against the broker's zenoh robot API (docs/robot-agent.md), its body
  simulated (`robot_agent.sim_robot`) in the cars' ground truth that ``serve --emulate``
  publishes; ``--speedup`` must be the broker's and the emulator's. Prints a report line.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from robot_agent.errors import RobotAgentError
from site_model import CommandError, Site, SiteFileError, load_site

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    maps = subparsers.add_parser("maps", help="floor point-cloud maps")
    maps_sub = maps.add_subparsers(dest="maps_command", required=True, metavar="ACTION")
    build = maps_sub.add_parser("build", help="generate every floor's map from its geometry")
    build.add_argument("--site", required=True, type=Path, help="site file (YAML)")
    build.add_argument("--resolution", type=float, default=0.02, help="voxel size, m")
    build.add_argument("--seed", type=int, default=0, help="seed of the simulated survey")
    build.set_defaults(func=_maps_build)

    evaluate = subparsers.add_parser("evaluate", help="perception experiments")
    ev_sub = evaluate.add_subparsers(dest="evaluate_command", required=True, metavar="WHAT")
    door = ev_sub.add_parser("door", help="door cycle at WP-E1 (paper Sections 4.1, 4.2)")
    door.add_argument("--site", required=True, type=Path)
    door.add_argument("--out", required=True, type=Path, help="folder for plots and table")
    door.add_argument("--floor", default="1")
    door.add_argument("--elevator", default="E1")
    door.add_argument("--rate", type=float, default=10.0, help="scans per second")
    door.add_argument("--seed", type=int, default=0)
    door.set_defaults(func=_evaluate_door)
    radish = ev_sub.add_parser("radish", help="ICP on a real CARMEN laser log")
    radish.add_argument("--log", required=True, type=Path, help="CARMEN log (.log or .log.gz)")
    radish.add_argument("--scans", type=int, default=None, help="odd scans to localise")
    radish.add_argument("--out", required=True, type=Path)
    radish.add_argument("--seed", type=int, default=0)
    radish.set_defaults(func=_evaluate_radish)

    agent = subparsers.add_parser("agent", help="the robot agent")
    agent_sub = agent.add_subparsers(dest="agent_command", required=True, metavar="ACTION")
    run = agent_sub.add_parser("run", help="run one robot's mission (its body simulated)")
    run.add_argument("--site", required=True, type=Path, help="site file (YAML)")
    run.add_argument("--robot", required=True, help="the robot's id")
    run.add_argument("--token", required=True, help="the robot's token (elevator-broker token)")
    run.add_argument(
        "--connect", action="append", required=True, help="zenoh endpoint of the broker"
    )
    run.add_argument(
        "--zenoh-config", metavar="FILE", help="zenoh JSON5 configuration (e.g. TLS) to start from"
    )
    run.add_argument("--mission", required=True, type=Path, help="mission file (YAML)")
    run.add_argument("--speedup", type=float, default=1.0, help="the emulator's speedup")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--duration", type=float, help="stop after this many seconds")
    run.set_defaults(func=_agent_run)


def _maps_build(args: argparse.Namespace) -> int:
    from robot_agent.pointmap import save_map
    from robot_agent.survey import build_survey_map, floor_scene

    if not args.resolution > 0:
        raise CommandError(f"--resolution must be positive, got {args.resolution}")
    site = _site(args.site)
    done: dict[Path, str] = {}
    for floor in site.floors:
        if floor.map is None:
            continue
        target = site.resolve(floor.map)
        if target in done:
            print(f"floor {floor.name}: {floor.map} (same map as floor {done[target]})")
            continue
        try:
            scene = floor_scene(site, floor.name)
            point_map = build_survey_map(scene, resolution_m=args.resolution, seed=args.seed)
        except (RobotAgentError, ValueError) as exc:
            raise CommandError(f"floor {floor.name}: {exc}") from exc
        save_map(target, point_map)
        done[target] = floor.name
        print(f"floor {floor.name}: {floor.map}: {len(point_map)} points ({point_map.source})")
    if not done:
        raise CommandError(f"{args.site}: no floor names a map file")
    return 0


def _evaluate_door(args: argparse.Namespace) -> int:
    from robot_agent.eval_door import run_door_evaluation
    from robot_agent.reports import door_table, write_door_report

    site = _site(args.site)
    try:
        site.floor(args.floor)
        site.elevator(args.elevator)
    except KeyError as exc:
        raise CommandError(f"{args.site}: unknown floor or elevator {exc}") from exc
    try:
        evaluation = run_door_evaluation(
            site, floor=args.floor, elevator_id=args.elevator, rate_hz=args.rate, seed=args.seed
        )
    except (RobotAgentError, ValueError) as exc:
        raise CommandError(str(exc)) from exc
    files = write_door_report(evaluation, args.out)
    print(door_table(evaluation))
    print("wrote " + ", ".join(str(f) for f in files))
    return 0


def _evaluate_radish(args: argparse.Namespace) -> int:
    from robot_agent.eval_radish import run_radish_evaluation
    from robot_agent.reports import write_radish_report

    if not args.log.is_file():
        raise CommandError(f"{args.log}: no such log file")
    if args.scans is not None and args.scans < 1:
        raise CommandError("--scans must be at least 1")
    try:
        evaluation = run_radish_evaluation(args.log, scans=args.scans, seed=args.seed)
    except RobotAgentError as exc:
        raise CommandError(str(exc)) from exc
    files = write_radish_report(evaluation, args.out, args.log.name)
    print(files[-1].read_text(encoding="utf-8"))
    print("wrote " + ", ".join(str(f) for f in files))
    return 0


def _site(path: Path) -> Site:
    try:
        return load_site(path)
    except SiteFileError as exc:
        raise CommandError(str(exc)) from exc


def _agent_run(args: argparse.Namespace) -> int:
    import asyncio
    import logging

    from fleet_tasks import Clock
    from robot_agent.link import LinkError
    from robot_agent.mission import load_mission
    from robot_agent.sim_fleet import RobotSetup, SimFleet

    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(message)s")
    site = _site(args.site)
    try:
        mission = load_mission(args.mission, site)
    except RobotAgentError as exc:
        raise CommandError(str(exc)) from exc
    if not args.speedup > 0:
        raise CommandError(f"--speedup must be > 0, not {args.speedup}")
    setup = RobotSetup(args.robot, args.token, (mission,), seed=args.seed)

    async def run() -> str:
        fleet = SimFleet(
            site, [setup], connect=args.connect, clock=Clock(speedup=args.speedup),
            zenoh_config=args.zenoh_config,
        )  # fmt: skip
        try:
            await fleet.start()
            return (await fleet.run(args.duration)).line()
        finally:
            await fleet.aclose()

    try:
        print(asyncio.run(run()))
    except (LinkError, ValueError) as exc:
        raise CommandError(str(exc)) from exc
    return 0
