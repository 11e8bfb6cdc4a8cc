"""`SqliteThread`: the writes of a SQLite file in a thread of their own, a transaction a hop.

Through aiosqlite every statement, cursor, fetch, BEGIN and COMMIT is a hand-off to the
driver's thread and back through the event loop: about twenty for a batch of rides, each
waiting its turn behind whatever else the loop has ready. On a loop busy with a thousand
robots that costs the loop about 2 ms of CPU a batch (and sets the tail of every request that
waits for it). Here a whole transaction runs as one call in this thread, on its own
connection, with SQLAlchemy's sync engine (the same tables, types and statements): one
hand-off, about 0.16 ms of the loop's CPU (`bench/api_load.py`, docs/design.md).

Its transactions BEGIN IMMEDIATE, as those of the async writer engine do (`configure_sqlite`),
so the two connections wait for each other's write lock within the busy timeout.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

from sqlalchemy import Connection, Engine
from sqlalchemy import create_engine as create_sync_engine
from sqlalchemy.engine import URL

from broker.db import configure_sqlite

__all__ = ["Committed", "SqliteThread"]

T = TypeVar("T")


class Committed(asyncio.CancelledError):
    """A cancellation that came while the thread ran a transaction that then committed."""


class SqliteThread:
    def __init__(self, url: URL) -> None:
        self._url = url.set(drivername="sqlite")  # the stdlib driver, called from one thread
        self._engine: Engine | None = None
        self._thread: ThreadPoolExecutor | None = None

    async def transaction(self, fn: Callable[[Connection], T]) -> T:
        """`fn` on a connection in one transaction, committed when it returns, in the thread.

        Cancelled while the thread runs it, it still waits for the outcome (the thread cannot
        be stopped mid-statement); the cancellation then goes on, as `Committed` if the
        transaction committed, so that a caller never takes it for one that was not run."""
        if self._thread is None:
            self._thread = ThreadPoolExecutor(1, thread_name_prefix="sqlite-writer")
        job = asyncio.wrap_future(self._thread.submit(self._run, fn))
        try:
            return await asyncio.shield(job)
        except asyncio.CancelledError:
            await asyncio.wait([job])
            if job.exception() is None:
                raise Committed() from None
            raise

    def _run(self, fn: Callable[[Connection], T]) -> T:
        if self._engine is None:
            self._engine = create_sync_engine(self._url, pool_size=1, max_overflow=0)
            configure_sqlite(self._engine)
        with self._engine.begin() as connection:
            return fn(connection)

    async def aclose(self) -> None:
        """Close the connection and the thread (a later `transaction` opens them again)."""
        thread, self._thread = self._thread, None
        if thread is not None:
            await asyncio.wrap_future(thread.submit(self._dispose))
            thread.shutdown()

    def _dispose(self) -> None:
        if self._engine is not None:
            self._engine.dispose()
            self._engine = None
