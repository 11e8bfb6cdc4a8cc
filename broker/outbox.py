"""The outbox: ride changes leave the engine here, are stored in order, then announced.

The engine adds every step's ride changes (`add`) and goes on at once: no database I/O runs
under its lock. One writer task stores what is pending in one transaction per batch, so that
fifty robots asking at once cost a few commits, not fifty; on PostgreSQL a batch of other rides
is stored beside the one in flight rather than after it. A request waits on the receipt of its
step: it is answered only once its change is stored, never before.

Errors are told apart by kind:
- transient (the connection is lost, the database is locked or down, the pool is exhausted):
  the whole batch stays pending and is tried again with a capped backoff; nothing is lost;
- permanent (a row the database refuses: a constraint, data it cannot hold): the batch is
  split and stored ride by ride, so that one bad ride never blocks the others; the rides that
  cannot be stored are reported (`failed`, the log, ``/readyz``) and their receipts fail.

Every change is announced (`on_stored`) after it is stored, in the order the engine made it
(when the broker stops, a batch stored beside one that is not is announced without waiting).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol

from sqlalchemy import exc as sa
from sqlalchemy.ext.asyncio import AsyncEngine, AsyncSession, async_sessionmaker

from broker.core.ride import Ride
from broker.db import on_disk
from broker.rides import service as rides
from broker.sqlite_thread import Committed, SqliteThread

__all__ = ["Fence", "Fenced", "NotStored", "Outbox", "is_transient"]

log = logging.getLogger(__name__)

_MOST_IN_FLIGHT = 2  # batches stored side by side (PostgreSQL)


class NotStored(Exception):
    """A change the broker could not store (yet). `transient`: it is kept and stored once the
    database answers again; otherwise the database refused it for good."""

    def __init__(self, message: str, *, transient: bool) -> None:
        super().__init__(message)
        self.transient = transient


class Fence(Protocol):
    """A replica's check that its term as arbiter holds (`broker.replicas.lease`): `sql`
    yields a row while it does (with `params`), locking what a successor must wait for;
    awaited on a session, it raises `Fenced` with `over` when the term is over."""

    @property
    def sql(self) -> str: ...
    @property
    def params(self) -> Mapping[str, object]: ...
    @property
    def over(self) -> str: ...

    async def __call__(self, session: AsyncSession) -> None: ...


class Fenced(Exception):
    """A replica whose term as arbiter is over tried to store (`broker.replicas.lease`): kept
    pending like a transient error; the replica is stepping down and stops the outbox."""


def is_transient(exc: BaseException) -> bool:
    """Worth retrying as it is: the database or the connection to it, not the data."""
    if isinstance(exc, Fenced):
        return True
    if isinstance(exc, sa.DBAPIError) and exc.connection_invalidated:
        return True
    return isinstance(
        exc,
        sa.OperationalError | sa.InterfaceError | sa.TimeoutError | OSError | TimeoutError,
    )


@dataclass(slots=True)
class _Batch:
    rides: dict[str, Ride] = field(default_factory=dict)  # the last version of each
    changes: list[Ride] = field(default_factory=list)  # every version, in order
    receipts: list[tuple[frozenset[str], asyncio.Future[None]]] = field(default_factory=list)

    def before(self, later: _Batch) -> _Batch:
        """This batch followed by a later one, as one."""
        return _Batch(
            {**self.rides, **later.rides},
            self.changes + later.changes,
            self.receipts + later.receipts,
        )


class Outbox:
    def __init__(
        self,
        sessionmaker: async_sessionmaker[AsyncSession],
        *,
        on_stored: Callable[[Ride], object],
        fence: Fence | None = None,
        backoff_initial_s: float = 0.05,
        backoff_max_s: float = 2.0,
    ) -> None:
        self._sessionmaker = sessionmaker
        bind = getattr(sessionmaker, "kw", {}).get("bind")
        dialect = bind.dialect.name if isinstance(bind, AsyncEngine) else None
        # PostgreSQL: each batch as one statement in autocommit (`rides.save_rides_at_once`)
        self._at_once = (
            bind.execution_options(isolation_level="AUTOCOMMIT")
            if isinstance(bind, AsyncEngine) and dialect == "postgresql"
            else None
        )
        # a SQLite file: each batch as one transaction in a thread of its own (`SqliteThread`)
        self._thread = (
            SqliteThread(bind.url)
            if isinstance(bind, AsyncEngine) and dialect == "sqlite" and on_disk(bind.url)
            else None
        )
        self._on_stored = on_stored
        self._fence = fence  # checked in each transaction before it commits (replicas)
        self._initial, self._max = backoff_initial_s, backoff_max_s
        self._pending = _Batch()
        self._flying: set[str] = set()  # the rides of the batches being stored
        # batches stored at once: one statement per connection on PostgreSQL (a replica's
        # arbiter too: its fence is a shared advisory lock, `broker.replicas.lease`); one
        # writer on SQLite
        self._most_in_flight = 1 if self._at_once is None else _MOST_IN_FLIGHT
        self._wake = asyncio.Event()
        self.failed: dict[str, str] = {}  # ride id -> why it could not be stored
        # transitions the database holds per live ride: what the next save appends (a ride
        # not here is new); None until `remember` says what a restart found
        self._stored: dict[str, int] | None = None
        self.last_error: str | None = None  # the last transient error, until a batch is stored

    def add(self, changes: list[Ride]) -> asyncio.Future[None]:
        """Queue these ride changes. The receipt is done once they are stored, or fails with
        `NotStored` if the database refused one of them."""
        receipt: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        # a waiter that gave up (its request answered 503) leaves the outcome to the log
        receipt.add_done_callback(lambda f: f.cancelled() or f.exception())
        if not changes:
            receipt.set_result(None)
            return receipt
        batch = self._pending
        for ride in changes:
            batch.rides[ride.id] = ride
            batch.changes.append(ride)
        batch.receipts.append((frozenset(r.id for r in changes), receipt))
        self._wake.set()
        return receipt

    def remember(self, rides: list[Ride]) -> None:
        """The rides the database holds at start (a restarted broker's live rides)."""
        self._stored = {ride.id: len(ride.history) for ride in rides}

    @property
    def pending(self) -> int:
        return len(self._pending.rides)

    async def run(self) -> None:
        """The writer: store pending batches until cancelled.

        On PostgreSQL a batch none of whose rides is being stored
        starts at once, beside the one being stored (at most `_MOST_IN_FLIGHT`): a request's
        change does not wait for the statement before it to come back. Batches are still
        announced and answered in the order they were made; a batch that holds a ride being
        stored waits for it."""
        flights: list[asyncio.Task[None]] = []
        try:
            while True:
                await self._wake.wait()
                self._wake.clear()
                for flight in [f for f in flights if f.done()]:
                    flights.remove(flight)
                    flight.result()  # what a flight could not handle stops the writer
                batch = self._pending
                if (
                    not batch.changes
                    or len(flights) >= self._most_in_flight
                    or not self._flying.isdisjoint(batch.rides)
                ):
                    continue  # a flight that ends wakes the writer
                self._pending = _Batch()
                self._flying.update(batch.rides)
                after = flights[-1] if flights else None
                flights.append(asyncio.create_task(self._fly(batch, after)))
        finally:  # the latest first, so that each puts its batch back in front of the later
            for flight in reversed(flights):
                flight.cancel()
                await asyncio.wait([flight])

    async def _fly(self, batch: _Batch, after: asyncio.Task[None] | None) -> None:
        """Store a batch, then announce it once the batch before it (`after`) is settled."""
        try:
            refused = await self._store_retrying(batch)
            try:
                if after is not None:
                    await asyncio.wait([after])  # never cancels the one before
            finally:  # stored: announced even when the writer stops meanwhile
                self._settle(batch, refused)
        finally:
            self._flying.difference_update(batch.rides)
            self._wake.set()

    async def flush(self) -> None:
        """Store what is pending now (retrying transient errors until it is stored)."""
        batch, self._pending = self._pending, _Batch()
        if batch.changes:
            self._settle(batch, await self._store_retrying(batch))

    async def _store_retrying(self, batch: _Batch) -> dict[str, str]:
        """`_store`, retried with a capped backoff while the errors are transient. Cancelled
        before it is stored, the batch goes back in front of what is pending."""
        delay = self._initial
        while True:
            try:
                refused = await self._store(batch)
                break
            except Committed:  # stopping, once it was stored
                self._settle(batch, {})
                raise
            except asyncio.CancelledError:  # stopping: keep it for the last flush
                self._pending = batch.before(self._pending)
                raise
            except Exception as exc:
                if not is_transient(exc):
                    raise
                self.last_error = f"{type(exc).__name__}: {exc}"
                log.warning(
                    "could not store %d rides (%s); retrying in %.2f s",
                    len(batch.rides),
                    self.last_error,
                    delay,
                )
            try:
                await asyncio.sleep(delay)
            except asyncio.CancelledError:  # stopping while the database is down: keep it
                self._pending = batch.before(self._pending)
                raise
            delay = min(self._max, delay * 2)
        self.last_error = None
        return refused

    def _settle(self, batch: _Batch, refused: dict[str, str]) -> None:
        """Announce what was stored and answer the receipts."""
        for ride in batch.changes:
            if ride.id not in refused:
                self._on_stored(ride)
        for ride_ids, receipt in batch.receipts:
            if receipt.done():  # its waiter gave up
                continue
            bad = {r: refused[r] for r in ride_ids if r in refused}
            if bad:
                why = "; ".join(f"ride {r}: {m}" for r, m in bad.items())
                receipt.set_exception(NotStored(why, transient=False))
            else:
                receipt.set_result(None)

    async def _store(self, batch: _Batch) -> dict[str, str]:
        """Store the batch in one transaction, or ride by ride if the database refuses it.
        Returns the rides it refused, with why."""
        try:
            await self._save(list(batch.rides.values()))
            return {}
        except Exception as exc:
            if is_transient(exc):
                raise
        refused: dict[str, str] = {}
        for ride in batch.rides.values():
            try:
                await self._save([ride])
            except Committed:  # only this ride: the batch is not stored
                raise asyncio.CancelledError() from None
            except Exception as exc:
                if is_transient(exc):
                    raise
                refused[ride.id] = f"{type(exc).__name__}: {str(exc).splitlines()[0]}"
                log.error("ride %s cannot be stored: %s", ride.id, refused[ride.id])
        self.failed.update(refused)
        return refused

    async def _save(self, batch: list[Ride]) -> None:
        fence = self._fence
        if self._at_once is not None and self._stored is not None:
            async with self._at_once.connect() as connection:
                held = await rides.save_rides_at_once(
                    connection, batch, stored=self._stored,
                    fence=fence.sql if fence else rides.UNFENCED,
                    fence_params=fence.params if fence else None,
                )  # fmt: skip
            if not held:
                raise Fenced(fence.over if fence else "unfenced")
        elif self._thread is not None and self._stored is not None and fence is None:
            writes = rides.sqlite_writes(batch, stored=self._stored)
            try:
                await self._thread.transaction(lambda connection: rides.save_on(connection, writes))
            except Committed:
                self._note_stored(batch)
                raise
        else:
            async with self._sessionmaker() as session:
                await rides.save_rides(session, batch, stored=self._stored)
                if fence is not None:
                    await fence(session)
                await session.commit()
        self._note_stored(batch)

    async def drain(self, *, within_s: float) -> None:
        """The last flush, when the broker stops: what is pending is stored, or after
        `within_s` (a database that does not answer) left pending and logged, never acknowledged:
        the robots re-send what they were not answered."""
        try:
            async with asyncio.timeout(within_s):
                await self.flush()
        except TimeoutError:
            log.error(
                "stopping with %d ride changes not stored: the database did not answer within "
                "%.1f s (%s); none was acknowledged",
                self.pending, within_s, self.last_error,
            )  # fmt: skip

    async def aclose(self) -> None:
        """Close what the writes hold open (a SQLite file's writer thread)."""
        if self._thread is not None:
            await self._thread.aclose()

    def _note_stored(self, batch: list[Ride]) -> None:
        """How many transitions the database now holds per live ride (ended ones are dropped)."""
        if self._stored is not None:
            for ride in batch:
                if ride.terminal:  # it changes no more
                    self._stored.pop(ride.id, None)
                else:
                    self._stored[ride.id] = len(ride.history)
