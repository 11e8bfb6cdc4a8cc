"""`elevator-broker`: the one command line of the project.

Each part registers its own sub-commands: the broker here (``migrate``, ``serve``, ``token``,
and ``zenoh-router`` in `broker.zenoh_router`),
the emulator in `elevator_adapters.cli` (``emulate``), the perception tools in `robot_agent.cli`
(``maps``, ``evaluate``). A sub-command is a function taking the parsed namespace and returning
the exit status; errors meant for the user are raised as `CommandError` and printed on stderr.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from site_model import CommandError

# modules that define `register(subparsers)`; imported lazily so one broken part cannot
# take the whole command line down
_PARTS = (
    "broker.commands",
    "broker.demo",
    "broker.zenoh_router",
    "elevator_adapters.cli",
    "robot_agent.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="elevator-broker", description="Fleet elevator broker and its tools."
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in _PARTS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CommandError as exc:
        print(f"elevator-broker {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
