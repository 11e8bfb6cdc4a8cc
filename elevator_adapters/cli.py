"""``elevator-broker emulate``: run a site's elevators emulated until Ctrl-C.

One emulated car per elevator of the site whose adapter is ``tcp`` (the device listens on the
adapter's host and port) or ``mqtt`` (the device joins the adapter's MQTT broker); people
call the cars at ``--people-rate`` a minute, seeded by ``--seed``; ``--speedup`` runs the
cars faster than real time (device timeouts stay in real time). Ground truth is published on
zenoh under ``sim/<site>/elevators/<id>/truth`` unless ``--zenoh off``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
from pathlib import Path
from typing import Any

from elevator_adapters.emulator.device import DeviceOptions
from elevator_adapters.emulator.runner import Emulator
from elevator_adapters.exceptions import EmulatorError
from site_model import MqttAdapterSpec, Site, SiteFileError, TcpAdapterSpec, load_site

__all__ = ["register"]

log = logging.getLogger("elevator_adapters.emulate")


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "emulate",
        help="run the site's elevators emulated: car, people and button device",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--site", required=True, type=Path, help="the site file (YAML)")
    parser.add_argument(
        "--people-rate", type=float, default=0.0, metavar="PER_MIN",
        help="people calling each car, per minute (default 0)",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="seed of the people (default 0)")
    parser.add_argument(
        "--speedup", type=float, default=1.0, metavar="X",
        help="simulated seconds per real second (default 1)",
    )  # fmt: skip
    parser.add_argument(
        "--max-hold", type=float, default=30.0, metavar="S",
        help="the device lets go of a door hold not renewed for this long (default 30)",
    )  # fmt: skip
    parser.add_argument(
        "--idle-timeout", type=float, default=15.0, metavar="S",
        help="the device hangs up on a client silent for this long (default 15)",
    )  # fmt: skip
    parser.add_argument(
        "--max-clients", type=int, default=4, metavar="N",
        help="simultaneous client sessions the device accepts (default 4)",
    )  # fmt: skip
    parser.add_argument(
        "--zenoh", choices=["off", "peer", "client"], default="peer",
        help="publish ground truth on zenoh in this mode (default peer)",
    )  # fmt: skip
    parser.add_argument(
        "--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
        help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )  # fmt: skip
    parser.add_argument(
        "--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
        help="zenoh endpoint to listen on (repeatable)",
    )  # fmt: skip
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from site_model import CommandError

    try:
        site = load_site(args.site)
    except SiteFileError as exc:
        raise CommandError(str(exc)) from exc
    if args.speedup <= 0 or args.people_rate < 0 or args.max_hold <= 0 or args.idle_timeout <= 0:
        raise CommandError(
            "--speedup, --max-hold and --idle-timeout must be > 0, --people-rate >= 0"
        )
    if args.max_clients < 1:
        raise CommandError("--max-clients must be at least 1")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    try:
        asyncio.run(_emulate(site, args))
    except EmulatorError as exc:
        raise CommandError(str(exc)) from exc
    return 0


def _open_zenoh(args: argparse.Namespace) -> Any:
    if args.zenoh == "off":
        return None
    import zenoh

    config: dict[str, Any] = {"mode": args.zenoh}
    if args.zenoh_connect:
        config["connect"] = {"endpoints": args.zenoh_connect}
    if args.zenoh_listen:
        config["listen"] = {"endpoints": args.zenoh_listen}
    try:
        return zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
    except zenoh.ZError as exc:
        raise EmulatorError(f"cannot open the zenoh session: {exc}") from exc


async def _emulate(site: Site, args: argparse.Namespace) -> None:
    session = _open_zenoh(args)
    options = DeviceOptions(
        max_hold_s=args.max_hold, idle_timeout_s=args.idle_timeout, max_clients=args.max_clients
    )
    try:
        async with Emulator(
            site, seed=args.seed, people_rate=args.people_rate, speedup=args.speedup,
            device_options=options, zenoh_session=session,
        ) as emulator:  # fmt: skip
            for car_id, car in emulator.cars.items():
                log.info("%s: %s", car_id, _where(car.spec.adapter, emulator, car_id))
            log.info("emulating %d car(s) of %s; Ctrl-C to stop", len(emulator.cars), site.name)
            await emulator.run_forever()
    finally:
        if session is not None:
            session.close()


def _where(adapter: Any, emulator: Emulator, car_id: str) -> str:
    if isinstance(adapter, TcpAdapterSpec):
        return f"button device on tcp {adapter.host}:{emulator.port(car_id)}"
    if isinstance(adapter, MqttAdapterSpec):
        topic = f"{adapter.topic_prefix}/{adapter.device_id}"
        return f"button device on mqtt {adapter.host}:{adapter.port} under {topic}"
    return "no device"
