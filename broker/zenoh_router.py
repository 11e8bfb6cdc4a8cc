"""``elevator-broker zenoh-router``: a zenoh router process, for sites without ``zenohd``.

The router is the eclipse-zenoh library's own, opened in ``mode: router`` from a JSON5
configuration file (``deploy/zenoh/router.json5``: TLS for the robots, plain TCP on the
services' network, access control); ``--set KEY=JSON5`` changes one key of it (``/`` between
the levels, as zenohd's ``--cfg``), e.g. ``--set 'listen/endpoints=["tls/0.0.0.0:7447"]'``.
It runs until SIGTERM or SIGINT. The same file runs under ``zenohd -c FILE`` unchanged.
"""

from __future__ import annotations

import argparse
import logging
import signal
import threading
from pathlib import Path
from typing import Any

from site_model import CommandError

__all__ = ["open_router", "register"]

log = logging.getLogger(__name__)


def register(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "zenoh-router",
        help="run a zenoh router (TLS, access control) from a JSON5 configuration file",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--config", required=True, type=Path, help="zenoh JSON5 configuration")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=JSON5", dest="overrides",
        help="change one key of the configuration, e.g. 'listen/endpoints=[\"tcp/0.0.0.0:7447\"]'",
    )  # fmt: skip
    parser.set_defaults(func=_run)


def open_router(config_file: Path, overrides: list[str]) -> Any:
    """The router's session (`CommandError` with the reason if it cannot open)."""
    import zenoh

    try:
        config = zenoh.Config.from_file(str(config_file))
        for item in overrides:
            key, sep, value = item.partition("=")
            if not sep or not key:
                raise CommandError(f"--set takes KEY=JSON5, not {item!r}")
            config.insert_json5(key, value)
        config.insert_json5("mode", '"router"')
        return zenoh.open(config)
    except zenoh.ZError as exc:
        reason = str(exc).split(" at /", 1)[0]  # without the Rust source locations
        raise CommandError(f"cannot start the zenoh router from {config_file}: {reason}") from exc


def _run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    stop = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.set())
    session = open_router(args.config, args.overrides)
    try:
        log.info("zenoh router %s up (%s)", session.zid(), args.config)
        stop.wait()
    finally:
        session.close()
    log.info("zenoh router stopped")
    return 0
