"""Database plumbing: the declarative `Base`, the `UTCDateTime` type, engines, sessions, migrations.

Nothing is built at import time. The FastAPI lifespan (and each CLI command) calls
`create_engine(url)` and `create_sessionmaker(engine)` and disposes the engine when done.
Two back-ends are supported with the same schema: SQLite through aiosqlite (a single-node
deployment, the default) and PostgreSQL through asyncpg. The schema is owned by Alembic
(`migrations/`); `upgrade_database(url)` brings any database to the head revision.
"""

from __future__ import annotations

from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TypedDict, TypeVar

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import JSON, Connection, DateTime, Dialect, Engine, MetaData, event
from sqlalchemy.engine import URL, make_url
from sqlalchemy.ext.asyncio import (
    AsyncEngine,
    AsyncSession,
    async_sessionmaker,
    create_async_engine,
)
from sqlalchemy.orm import DeclarativeBase
from sqlalchemy.pool import ConnectionPoolEntry, StaticPool
from sqlalchemy.types import TypeDecorator

__all__ = [
    "NAMING_CONVENTION",
    "Base",
    "PoolOptions",
    "UTCDateTime",
    "alembic_config",
    "configure_sqlite",
    "create_engine",
    "create_read_engine",
    "create_sessionmaker",
    "current_revision",
    "downgrade_database",
    "head_revision",
    "migrating_on",
    "on_disk",
    "upgrade_database",
    "utcnow",
]

T = TypeVar("T")

# Constraint names are part of the schema: a convention makes them predictable, so that a
# later migration can drop or alter them by name on every back-end (SQLite batch mode needs it).
NAMING_CONVENTION: dict[str, str] = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def utcnow() -> datetime:
    """The current time, timezone-aware UTC: the only clock the models use."""
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """A timestamp that is always timezone-aware UTC in Python.

    PostgreSQL stores it as ``timestamp with time zone``; SQLite has no time zones, so it stores
    naive UTC. Values read back are aware UTC on both. Naive datetimes are refused on the way in:
    guessing their zone is how off-by-hours bugs are born.
    """

    impl = DateTime(timezone=True)
    cache_ok = True

    def load_dialect_impl(self, dialect: Dialect) -> Any:
        timezone = dialect.name == "postgresql"
        return dialect.type_descriptor(DateTime(timezone=timezone))

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None or value.utcoffset() is None:
            raise ValueError(f"naive datetime {value.isoformat()} given: use an aware UTC time")
        value = value.astimezone(UTC)
        if dialect.name != "postgresql":
            value = value.replace(tzinfo=None)
        return value

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            return value.replace(tzinfo=UTC)
        return value.astimezone(UTC)


class Base(DeclarativeBase):
    """The one declarative base of the broker; `broker.models` imports every table onto it."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map = {  # noqa: RUF012  (SQLAlchemy reads this class attribute)
        datetime: UTCDateTime(),
        dict[str, Any]: JSON(),
    }


# --- engines and sessions -------------------------------------------------------------------


def configure_sqlite(engine: Engine, *, begin: str = "BEGIN IMMEDIATE") -> None:
    """Foreign keys on, WAL journal, and real transactions (`begin` emitted by SQLAlchemy).

    The sqlite3 driver's legacy transaction control does not BEGIN before SELECT or SAVEPOINT,
    which breaks SAVEPOINTs (nested transactions, the rolled-back test transaction) and
    repeatable reads; the documented fix is to disable it and emit BEGIN ourselves. A writer's
    transactions BEGIN IMMEDIATE: they take the write lock first, so that writers on several
    connections (the outbox's thread, the command line) wait for each other within the busy
    timeout; a deferred transaction that read and then writes after another connection's
    commit fails at once ("database is locked"), whatever the timeout.
    """

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: ConnectionPoolEntry) -> None:
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        try:
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA busy_timeout=5000")
        finally:
            cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Connection) -> None:
        connection.exec_driver_sql(begin)


class PoolOptions(TypedDict, total=False):
    """What `create_engine` and `create_read_engine` take beside the URL, from the settings."""

    echo: bool
    pool_size: int
    max_overflow: int
    pool_timeout_s: float
    pre_ping: bool


def create_engine(
    url: str,
    *,
    echo: bool = False,
    pool_size: int = 10,
    max_overflow: int = 10,
    pool_timeout_s: float = 30.0,
    pre_ping: bool = False,
) -> AsyncEngine:
    """An async engine for ``sqlite+aiosqlite:///path`` or ``postgresql+asyncpg://...``.

    For a SQLite file the parent folder is created, and the engine has exactly one connection:
    SQLite takes one writer at a time, and a second connection that read and then wants to
    write fails at once with "database is locked" (its busy handler cannot help there). One
    connection serialises the broker's short transactions instead; a request that cannot get
    it within `pool_timeout_s` fails with the pool's `TimeoutError` (answered 503).
    ``sqlite+aiosqlite://`` (in memory) uses one shared connection, so every session sees the
    same database. PostgreSQL gets a pool of `pool_size` (+ `max_overflow`) connections,
    tested before each use only with `pre_ping` (with asyncpg a test is a transaction of its
    own: three round trips, more than the lookups it would guard; without it, a connection the
    database dropped fails its one use and SQLAlchemy discards it and every older one).
    """
    parsed = make_url(url)
    if parsed.get_backend_name() == "sqlite":
        if not on_disk(parsed):
            engine = create_async_engine(url, echo=echo, poolclass=StaticPool)
        else:
            Path(parsed.database or "").expanduser().parent.mkdir(parents=True, exist_ok=True)
            engine = create_async_engine(
                url, echo=echo, pool_size=1, max_overflow=0, pool_timeout=pool_timeout_s
            )
        configure_sqlite(engine.sync_engine)
        return engine
    return create_async_engine(
        url,
        echo=echo,
        pool_pre_ping=pre_ping,
        pool_size=pool_size,
        max_overflow=max_overflow,
        pool_timeout=pool_timeout_s,
    )


def create_read_engine(
    url: str,
    *,
    connections: int = 4,
    echo: bool = False,
    pre_ping: bool = False,
    pool_size: int = 10,
    max_overflow: int = 10,
    pool_timeout_s: float = 30.0,
) -> AsyncEngine | None:
    """The engine of the sessions that only read (the lookups a request makes: its token, a
    re-sent request, an ended ride), beside the writer's:
    - SQLite file: `connections` read-only connections; in WAL mode readers never wait for the
      writer nor it for them, so the lookups do not queue behind the writes;
    - PostgreSQL: a pool of `pool_size` (+ `max_overflow`) in autocommit, so that a
      lookup is its one statement, without BEGIN and ROLLBACK round trips (it sees what is
      committed when it runs, as every statement of a READ COMMITTED transaction does). Under
      a thousand robots' load this halved a ride request's lookup (3.7 -> 2.1 ms);
    - None for an in-memory SQLite database (its one connection serves both).
    A read that gets no connection within `pool_timeout_s` fails with the pool's
    `TimeoutError` (answered 503), as a write does."""
    parsed = make_url(url)
    if parsed.get_backend_name() == "postgresql":
        return create_async_engine(
            url, echo=echo, isolation_level="AUTOCOMMIT", pool_pre_ping=pre_ping,
            pool_size=pool_size, max_overflow=max_overflow, pool_timeout=pool_timeout_s,
        )  # fmt: skip
    if parsed.get_backend_name() != "sqlite" or not on_disk(parsed):
        return None
    engine = create_async_engine(
        url, echo=echo, pool_size=connections, max_overflow=0, pool_timeout=pool_timeout_s
    )
    configure_sqlite(engine.sync_engine, begin="BEGIN")  # it only reads

    @event.listens_for(engine.sync_engine, "connect")
    def _read_only(dbapi_connection: Any, _record: ConnectionPoolEntry) -> None:
        cursor = dbapi_connection.cursor()
        try:
            cursor.execute("PRAGMA query_only=ON")
        finally:
            cursor.close()

    return engine


def on_disk(url: URL) -> bool:
    """A SQLite URL names a file (not an in-memory database)."""
    database = url.database or ""
    return not (database in ("", ":memory:") or database.startswith("file::memory:"))


def create_sessionmaker(engine: AsyncEngine) -> async_sessionmaker[AsyncSession]:
    """Sessions that keep their objects usable after commit (``expire_on_commit=False``)."""
    return async_sessionmaker(engine, expire_on_commit=False)


# --- migrations ------------------------------------------------------------------------------


def alembic_config(url: str | None = None) -> Config:
    """An Alembic `Config` built in code: no alembic.ini, works from any cwd and when installed.

    The database URL travels in ``config.attributes["database_url"]`` (not the ini options,
    whose ``%`` interpolation would mangle passwords, and not the environment). To write a new
    revision: ``alembic.command.revision(alembic_config(url), message=..., autogenerate=True)``.
    """
    import migrations  # the package next to broker/, installed with it

    # __path__, not __file__: an editable install may map the folder as a namespace package
    script_location = Path(next(iter(migrations.__path__)))
    config = Config()
    config.set_main_option("script_location", str(script_location))
    if url is not None:
        config.attributes["database_url"] = url
    return config


def head_revision() -> str | None:
    """The newest revision of `migrations/versions`."""
    return ScriptDirectory.from_config(alembic_config()).get_current_head()


async def upgrade_database(url: str) -> None:
    """Bring the database at `url` to the head revision (idempotent)."""
    await _on_connection(url, lambda config: command.upgrade(config, "head"), migrating=True)


async def downgrade_database(url: str, revision: str = "base") -> None:
    """Step the database at `url` back to `revision` (``base``: drop every table)."""
    await _on_connection(url, lambda config: command.downgrade(config, revision), migrating=True)


async def current_revision(url: str) -> str | None:
    """The revision the database is at, None for a database never migrated."""

    def read(config: Config) -> str | None:
        connection = config.attributes["connection"]
        return MigrationContext.configure(connection).get_current_revision()

    return await _on_connection(url, read, migrating=False)


def migrating_on(connection: Connection, fn: Callable[[], T]) -> T:
    """Run `fn`, which migrates the database through `connection`, the safe way for SQLite.

    On SQLite, foreign keys are off while migrating, as Alembic advises for batch mode: a batch
    migration rebuilds a table (copy, drop, rename), and dropping a parent table with foreign
    keys on would cascade-delete its children. ``PRAGMA foreign_key_check`` then verifies,
    before the caller commits, that the migrated data is still consistent.
    Call it first thing on a fresh connection (a PRAGMA is ignored inside a transaction).
    """
    if connection.dialect.name != "sqlite":
        return fn()
    if connection.in_transaction():
        raise RuntimeError("migrating_on needs a connection outside a transaction")
    cursor = connection.connection.dbapi_connection.cursor()  # type: ignore[union-attr]
    try:
        cursor.execute("PRAGMA foreign_keys=OFF")
    finally:
        cursor.close()
    result = fn()
    broken = connection.exec_driver_sql("PRAGMA foreign_key_check").all()
    if broken:
        raise RuntimeError(f"the migration broke foreign keys: {broken[:5]}")
    return result


async def _on_connection(url: str, fn: Callable[[Config], T], *, migrating: bool) -> T:
    """Run the sync Alembic `fn(config)` on one connection of a fresh engine, then commit.

    This is Alembic's connection-sharing recipe for asyncio: env.py finds the connection in
    ``config.attributes["connection"]`` and runs on it instead of making its own engine.
    """
    engine = create_engine(url)
    try:
        async with engine.connect() as connection:

            def run(sync_connection: Connection) -> T:
                config = alembic_config(url)
                config.attributes["connection"] = sync_connection
                if migrating:
                    return migrating_on(sync_connection, lambda: fn(config))
                return fn(config)

            result = await connection.run_sync(run)
            await connection.commit()
            return result
    finally:
        await engine.dispose()
