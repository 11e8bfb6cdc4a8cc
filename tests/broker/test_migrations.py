"""The Alembic migrations build exactly the schema of the models, on both back-ends."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import Connection, inspect

import broker.models  # noqa: F401  (every table on Base.metadata)
from broker.db import (
    Base,
    alembic_config,
    create_engine,
    current_revision,
    downgrade_database,
    head_revision,
    upgrade_database,
)


def _tables(connection: Connection) -> set[str]:
    return set(inspect(connection).get_table_names()) - {"alembic_version"}


def _diff(connection: Connection) -> list[Any]:
    context = MigrationContext.configure(connection, opts={"compare_type": True})
    return list(compare_metadata(context, Base.metadata))


async def _inspect(url: str) -> tuple[set[str], list[Any]]:
    engine = create_engine(url)
    try:
        async with engine.connect() as connection:
            tables = await connection.run_sync(_tables)
            diff = await connection.run_sync(_diff)
        return tables, diff
    finally:
        await engine.dispose()


async def test_upgrade_head_builds_exactly_the_models(empty_database_url: str) -> None:
    assert await current_revision(empty_database_url) is None
    await upgrade_database(empty_database_url)
    assert await current_revision(empty_database_url) == head_revision()

    tables, diff = await _inspect(empty_database_url)
    assert tables == set(Base.metadata.tables)
    assert diff == []


async def test_upgrade_is_idempotent(empty_database_url: str) -> None:
    await upgrade_database(empty_database_url)
    await upgrade_database(empty_database_url)
    assert await current_revision(empty_database_url) == head_revision()


async def test_downgrade_to_base_then_upgrade_again(empty_database_url: str) -> None:
    await upgrade_database(empty_database_url)
    await downgrade_database(empty_database_url, "base")
    assert await current_revision(empty_database_url) is None
    tables, _ = await _inspect(empty_database_url)
    assert tables == set()

    await upgrade_database(empty_database_url)
    tables, diff = await _inspect(empty_database_url)
    assert tables == set(Base.metadata.tables)
    assert diff == []


async def test_the_session_database_is_at_head(database_url: str) -> None:
    assert await current_revision(database_url) == head_revision()


def test_alembic_commands_on_their_own_engine(
    empty_database_url: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """env.py without a shared connection: it builds its own async engine (``asyncio.run``)."""
    config = alembic_config(empty_database_url)
    command.upgrade(config, "head")
    assert asyncio.run(current_revision(empty_database_url)) == head_revision()
    command.downgrade(config, "base")
    assert asyncio.run(current_revision(empty_database_url)) is None

    capsys.readouterr()
    command.upgrade(config, "head", sql=True)  # offline: prints the SQL script
    script = capsys.readouterr().out
    assert "CREATE TABLE rides" in script and "CREATE TABLE ride_transitions" in script
