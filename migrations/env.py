"""Alembic environment of the broker: async engines, SQLite batch mode, no alembic.ini.

Run it through `broker.db.upgrade_database(url)` (or ``elevator-broker migrate``). It works in
two ways:
- a caller passes a live sync `Connection` in ``config.attributes["connection"]`` (what
  `broker.db` does, and what tests do to migrate inside their own transaction): migrations run
  on it and the caller commits;
- otherwise it builds an async engine for ``config.attributes["database_url"]`` (falling back
  to the ``sqlalchemy.url`` option, then to the broker settings) and runs on one of its
  connections through ``connection.run_sync``.
"""

from __future__ import annotations

import asyncio
from typing import Any

from alembic import context
from alembic.autogenerate.api import AutogenContext
from sqlalchemy import Connection

import broker.models  # noqa: F401  (puts every table on Base.metadata)
from broker.db import Base, UTCDateTime, create_engine, migrating_on

config = context.config
target_metadata = Base.metadata


def render_item(type_: str, obj: Any, autogen_context: AutogenContext) -> str | bool:
    """Autogenerate renders `UTCDateTime` as a plain ``sa.DateTime(timezone=True)``.

    Migrations stay frozen: they must not import application types that may change later.
    """
    if type_ == "type" and isinstance(obj, UTCDateTime):
        return "sa.DateTime(timezone=True)"
    return False


def _database_url() -> str:
    url = config.attributes.get("database_url") or config.get_main_option("sqlalchemy.url")
    if url:
        return str(url)
    from broker.config import get_settings

    return get_settings().database.url


def do_run_migrations(connection: Connection) -> None:
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        compare_type=True,
        # SQLite cannot ALTER most things: batch mode rebuilds the table instead
        render_as_batch=connection.dialect.name == "sqlite",
        render_item=render_item,
    )
    with context.begin_transaction():
        context.run_migrations()


async def run_async_migrations() -> None:
    engine = create_engine(_database_url())
    try:
        async with engine.connect() as connection:
            await connection.run_sync(
                lambda sync_connection: migrating_on(
                    sync_connection, lambda: do_run_migrations(sync_connection)
                )
            )
            await connection.commit()
    finally:
        await engine.dispose()


def run_migrations_offline() -> None:
    """``alembic upgrade --sql``: emit the SQL script instead of running it."""
    context.configure(
        url=_database_url(),
        target_metadata=target_metadata,
        literal_binds=True,
        dialect_opts={"paramstyle": "named"},
        render_item=render_item,
    )
    with context.begin_transaction():
        context.run_migrations()


if context.is_offline_mode():
    run_migrations_offline()
elif (shared := config.attributes.get("connection")) is not None:
    do_run_migrations(shared)
else:
    asyncio.run(run_async_migrations())
