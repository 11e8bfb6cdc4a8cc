"""The broker's sub-commands of ``elevator-broker``: ``migrate``, ``token`` and ``serve``.

Output discipline: ``token create`` prints the token alone on stdout (so that
``TOKEN=$(elevator-broker token create --robot r1)`` works); every message for people goes to
stderr. ``token list`` prints its table on stdout.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from collections.abc import Awaitable, Callable, Coroutine
from datetime import datetime
from pathlib import Path
from typing import Any, TypeVar

from sqlalchemy import exc as sa_exc
from sqlalchemy.engine import make_url
from sqlalchemy.ext.asyncio import AsyncSession

from broker.audit.service import record
from broker.auth import service as auth
from broker.config import get_settings, replica_problem
from broker.db import create_engine, create_sessionmaker, current_revision, upgrade_database
from site_model import CommandError

T = TypeVar("T")


def register(subparsers: Any) -> None:
    """Add ``migrate``, ``token`` and ``serve`` to the ``elevator-broker`` parser."""
    migrate = subparsers.add_parser("migrate", help="bring the database schema up to date")
    _database_option(migrate)
    migrate.set_defaults(func=_migrate)

    token = subparsers.add_parser("token", help="manage the bearer tokens of robots and operators")
    actions = token.add_subparsers(dest="token_command", required=True, metavar="ACTION")

    create = actions.add_parser("create", help="create a token and print it (once) on stdout")
    who = create.add_mutually_exclusive_group(required=True)
    who.add_argument("--robot", metavar="ID", help="a token for this robot (registered if new)")
    who.add_argument("--operator", metavar="NAME", help="a token for this operator")
    create.add_argument("--role", choices=auth.OPERATOR_ROLES, help="role of an operator token")
    _database_option(create)
    create.set_defaults(func=_token_create)

    listing = actions.add_parser("list", help="list tokens (prefixes only, never the secrets)")
    _database_option(listing)
    listing.set_defaults(func=_token_list)

    revoke = actions.add_parser("revoke", help="revoke a token by its id (see `token list`)")
    revoke.add_argument("id", type=int, help="credential id")
    _database_option(revoke)
    revoke.set_defaults(func=_token_revoke)

    serve = subparsers.add_parser("serve", help="run the broker (REST API and event stream)")
    serve.add_argument("--site", metavar="FILE", type=Path, help="site file (or BROKER_SITE_FILE)")
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on")
    serve.add_argument("--port", type=int, default=8000, help="port to listen on")
    serve.add_argument(
        "--emulate",
        action="store_true",
        help="also run the site's elevators emulated (car, people and button device) in this "
        "process, on the adapters' addresses: a whole building on one machine",
    )
    serve.add_argument(
        "--people-rate",
        type=float,
        default=None,
        metavar="PER_MIN",
        help="with --emulate: people calling each car per minute "
        "(default BROKER_EMULATOR__PEOPLE_RATE, 1)",
    )
    serve.add_argument(
        "--seed",
        type=int,
        default=None,
        help="with --emulate: seed of the emulated people (default BROKER_EMULATOR__SEED, 1)",
    )
    _database_option(serve)
    serve.set_defaults(func=_serve)


def _database_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--database-url",
        metavar="URL",
        help="SQLAlchemy async URL (default: BROKER_DATABASE__URL or the SQLite file in data/)",
    )


def _database_url(args: argparse.Namespace) -> str:
    return str(args.database_url or get_settings().database.url)


def _shown(url: str) -> str:
    return make_url(url).render_as_string(hide_password=True)


def _run(coro: Coroutine[Any, Any, T]) -> T:
    """Run a coroutine; a database that cannot be reached becomes one readable line."""
    try:
        return asyncio.run(coro)
    except (OSError, sa_exc.OperationalError, sa_exc.InterfaceError) as exc:
        raise CommandError(f"cannot use the database: {exc}") from exc


async def _with_session(url: str, fn: Callable[[AsyncSession], Awaitable[T]]) -> T:
    """Migrate `url` if needed, then run `fn` in one committed session."""
    await upgrade_database(url)
    engine = create_engine(url)
    try:
        async with create_sessionmaker(engine)() as session:
            result = await fn(session)
            await session.commit()
            return result
    finally:
        await engine.dispose()


# --- migrate ---------------------------------------------------------------------------------


def _migrate(args: argparse.Namespace) -> int:
    url = _database_url(args)

    async def run() -> tuple[str | None, str | None]:
        before = await current_revision(url)
        await upgrade_database(url)
        return before, await current_revision(url)

    before, after = _run(run())
    if before == after:
        print(f"database {_shown(url)} is up to date at revision {after}", file=sys.stderr)
    else:
        print(
            f"migrated database {_shown(url)} from {before or 'empty'} to revision {after}",
            file=sys.stderr,
        )
    return 0


# who did it, in the audit log, for what the command line does (it runs on the broker's host)
CLI_ACTOR = "cli"


# --- token -----------------------------------------------------------------------------------


def _token_create(args: argparse.Namespace) -> int:
    if args.robot is not None and args.role is not None:
        raise CommandError("--role is for operator tokens; a robot token has role 'robot'")
    if args.operator is not None and args.role is None:
        raise CommandError("an operator token needs --role viewer|operator|admin")

    async def create(session: AsyncSession) -> tuple[int, str]:
        if args.robot is not None:
            try:
                row, token = await auth.create_robot_credential(session, robot_id=args.robot)
            except ValueError as exc:
                raise CommandError(str(exc)) from exc
        else:
            row, token = await auth.create_credential(
                session, kind="operator", subject=args.operator, role=args.role
            )
        await record(
            session,
            actor=CLI_ACTOR,
            action="token.create",
            target=f"{row.kind}:{row.subject}",
            detail={"credential_id": row.id, "role": row.role, "prefix": row.token_prefix},
        )
        return row.id, token

    try:
        credential_id, token = _run(_with_session(_database_url(args), create))
    except ValueError as exc:
        raise CommandError(str(exc)) from exc
    print(token)
    who = f"robot {args.robot}" if args.robot is not None else f"operator {args.operator}"
    print(f"created credential {credential_id} for {who}; keep the token secret", file=sys.stderr)
    return 0


def _when(value: datetime | None) -> str:
    return value.strftime("%Y-%m-%d %H:%M:%SZ") if value is not None else "-"


def _token_list(args: argparse.Namespace) -> int:
    rows = _run(_with_session(_database_url(args), auth.list_credentials))
    table = [("ID", "PREFIX", "KIND", "SUBJECT", "ROLE", "CREATED", "REVOKED", "LAST USED")]
    table += [
        (
            str(r.id),
            r.token_prefix,
            r.kind,
            r.subject,
            r.role,
            _when(r.created_at),
            _when(r.revoked_at),
            _when(r.last_used_at),
        )
        for r in rows
    ]
    widths = [max(len(row[i]) for row in table) for i in range(len(table[0]))]
    for row in table:
        print(
            "  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip()
        )
    return 0


def _token_revoke(args: argparse.Namespace) -> int:
    async def revoke(session: AsyncSession) -> bool:
        row = await auth.revoke(session, credential_id=args.id)
        if row is not None:
            await record(
                session,
                actor=CLI_ACTOR,
                action="token.revoke",
                target=f"{row.kind}:{row.subject}",
                detail={"credential_id": row.id},
            )
        return row is not None

    if not _run(_with_session(_database_url(args), revoke)):
        raise CommandError(f"no credential with id {args.id}")
    print(f"revoked credential {args.id}", file=sys.stderr)
    return 0


# --- serve -----------------------------------------------------------------------------------


def _serve(args: argparse.Namespace) -> int:
    from site_model import SiteFileError, load_site

    settings = get_settings()
    site_file: Path | None = args.site or settings.site_file
    if site_file is None:
        raise CommandError("no site file: give --site FILE or set BROKER_SITE_FILE")
    try:
        site = load_site(site_file)
    except SiteFileError as exc:
        raise CommandError(str(exc)) from exc
    update: dict[str, Any] = {"site_file": site_file}
    emulator = {
        k: v for k, v in (("people_rate", args.people_rate), ("seed", args.seed)) if v is not None
    }
    update["emulator"] = settings.emulator.model_copy(update=emulator)
    if args.database_url:
        update["database"] = settings.database.model_copy(update={"url": args.database_url})
    settings = settings.model_copy(update=update)
    problem = replica_problem(settings)
    if problem is not None:
        raise CommandError(problem)
    _run(upgrade_database(settings.database.url))

    from broker import app  # lazily: the app pulls in FastAPI and the whole broker
    from broker.robot_api.transport import ZenohUnavailable
    from elevator_adapters.exceptions import EmulatorError

    try:
        app.serve(settings, site, host=args.host, port=args.port, emulate=args.emulate)
    except EmulatorError as exc:  # e.g. a device port already taken
        raise CommandError(f"cannot emulate the elevators: {exc}") from exc
    except ZenohUnavailable as exc:  # e.g. the robot API's port already taken
        raise CommandError(str(exc)) from exc
    return 0
