"""Shared fixtures of the whole suite: databases, and checks that apply to every test.

Databases (every test that asks for one runs on both back-ends):
- `database_url`: a migrated database (``upgrade head``), one per back-end per test session:
  a SQLite file in a temporary folder, and a fresh uniquely named PostgreSQL database on
  127.0.0.1:5432 (marked ``postgres``; dropped at the end of the session). Tests that commit
  through their own engine (the CLI) must use `empty_database_url` instead.
- `engine`: an async engine on it.
- `connection` / `session`: one outer transaction per test, rolled back at the end; the session
  joins it with ``join_transaction_mode="create_savepoint"``, so code under test may call
  ``session.commit()`` and ``session.rollback()`` freely and still leaves nothing behind.
- `session_factory`: an ``async_sessionmaker`` bound to the same rolled-back connection, for an
  app under test (``app.state.sessionmaker = session_factory``). Its sessions share one
  connection: use them one after the other, not concurrently.
- `empty_database_url`: a brand-new empty database per test, for migrations and the CLI.

PostgreSQL is never skipped: if it cannot be reached the ``postgres`` tests fail and say so.
Its admin URL can be changed with ``BROKER_TEST_POSTGRES_ADMIN_URL`` (an asyncpg DSN to the
``postgres`` database).
"""

from __future__ import annotations

import asyncio
import os
import uuid
from collections.abc import AsyncIterator, Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
from hypothesis import settings as hypothesis_settings
from sqlalchemy.ext.asyncio import AsyncConnection, AsyncEngine, AsyncSession, async_sessionmaker

from broker.db import create_engine, upgrade_database

# property tests draw the same examples on every run (randomness is seeded); set
# HYPOTHESIS_PROFILE=explore to search afresh
hypothesis_settings.register_profile("seeded", derandomize=True, print_blob=True)
hypothesis_settings.register_profile("explore", print_blob=True)
hypothesis_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "seeded"))

POSTGRES_ADMIN_DSN = os.environ.get(
    "BROKER_TEST_POSTGRES_ADMIN_URL", "postgresql://postgres@127.0.0.1:5432/postgres"
)
BACKENDS = ["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)]
TASK_GRACE_S = 1.0


def _run_in_thread(fn: Callable[[], Any]) -> Any:
    """Run `asyncio.run(fn())` in a thread: session fixtures are sync and must not disturb the
    event loop pytest-asyncio gives each test."""
    with ThreadPoolExecutor(max_workers=1) as pool:
        return pool.submit(lambda: asyncio.run(fn())).result()


class _PostgresUnreachable(RuntimeError):
    pass


async def _admin(sql: str) -> None:
    import asyncpg

    try:
        connection = await asyncpg.connect(POSTGRES_ADMIN_DSN, timeout=5)
    except (OSError, asyncpg.PostgresError, TimeoutError) as exc:
        raise _PostgresUnreachable(str(exc)) from exc
    try:
        await connection.execute(sql)
    finally:
        await connection.close()


def _admin_sync(sql: str) -> None:
    try:
        _run_in_thread(lambda: _admin(sql))
    except _PostgresUnreachable as exc:
        problem = str(exc)
    else:
        return
    pytest.fail(
        f"PostgreSQL is not reachable at {POSTGRES_ADMIN_DSN} ({problem}). The postgres tests "
        "need it: start it (CI does), or deselect them with -m 'not postgres'.",
        pytrace=False,
    )


class _Databases:
    """Creates empty databases of one back-end and drops the PostgreSQL ones at the end."""

    def __init__(self, backend: str, folder: Path) -> None:
        self.backend = backend
        self.folder = folder
        self.created: list[str] = []

    def new(self) -> str:
        name = f"broker_test_{uuid.uuid4().hex[:12]}"
        if self.backend == "sqlite":
            return f"sqlite+aiosqlite:///{self.folder / name}.db"
        _admin_sync(f'CREATE DATABASE "{name}"')
        self.created.append(name)
        host_part = POSTGRES_ADMIN_DSN.split("://", 1)[1].rsplit("/", 1)[0]
        return f"postgresql+asyncpg://{host_part}/{name}"

    def drop_all(self) -> None:
        for name in self.created:
            _admin_sync(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture(scope="session", params=BACKENDS)
def _databases(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[_Databases]:
    databases = _Databases(request.param, tmp_path_factory.mktemp(f"db-{request.param}"))
    try:
        yield databases
    finally:
        databases.drop_all()


@pytest.fixture(scope="session")
def database_url(_databases: _Databases) -> str:
    """A migrated database of the test session (one per back-end)."""
    url = _databases.new()
    _run_in_thread(lambda: upgrade_database(url))
    return url


@pytest.fixture
def empty_database_url(_databases: _Databases) -> str:
    """A new empty database for this test alone."""
    return _databases.new()


@pytest.fixture
async def engine(database_url: str) -> AsyncIterator[AsyncEngine]:
    engine = create_engine(database_url)
    try:
        yield engine
    finally:
        await engine.dispose()


@pytest.fixture
async def connection(engine: AsyncEngine) -> AsyncIterator[AsyncConnection]:
    """A connection inside an outer transaction that is rolled back after the test."""
    async with engine.connect() as connection:
        outer = await connection.begin()
        try:
            yield connection
        finally:
            if outer.is_active:
                await outer.rollback()


@pytest.fixture
def session_factory(connection: AsyncConnection) -> async_sessionmaker[AsyncSession]:
    return async_sessionmaker(
        bind=connection, expire_on_commit=False, join_transaction_mode="create_savepoint"
    )


@pytest.fixture
async def session(
    session_factory: async_sessionmaker[AsyncSession],
) -> AsyncIterator[AsyncSession]:
    async with session_factory() as session:
        yield session


# --- checks on every test --------------------------------------------------------------------


@pytest.fixture(autouse=True)
async def _no_task_left_running() -> AsyncIterator[None]:
    """Fail a test that leaves asyncio tasks running (after a short grace to finish)."""
    before = asyncio.all_tasks()
    yield
    current = asyncio.current_task()
    loop = asyncio.get_running_loop()
    deadline = loop.time() + TASK_GRACE_S
    while True:
        left = {t for t in asyncio.all_tasks() - before if t is not current and not t.done()}
        if not left or loop.time() >= deadline:
            break
        await asyncio.sleep(0.02)
    if left:
        for task in left:
            task.cancel()
        await asyncio.gather(*left, return_exceptions=True)
        names = ", ".join(sorted(f"{t.get_name()} ({t.get_coro()!r})" for t in left))
        pytest.fail(f"the test left {len(left)} task(s) running: {names}", pytrace=False)
