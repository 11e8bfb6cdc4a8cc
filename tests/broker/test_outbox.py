"""The outbox on the real databases: one ride the database refuses never blocks the others,
a database that is down loses nothing, and a receipt is done only once its change is stored."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import sqlite3
from collections.abc import AsyncIterator, Callable

import pytest
from sqlalchemy import select, text
from sqlalchemy.engine import make_url
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.core.ride import Ride, RideEvent, advance, new_ride
from broker.db import create_engine, create_sessionmaker, upgrade_database
from broker.outbox import Fenced, NotStored, Outbox
from broker.rides import service as rides
from broker.rides.models import RideRow
from broker.robots.models import RobotRow

from .harness import wait_for


def _ride(ride_id: str, *, robot: str = "amr-1", at: float = 1_700_000_000.0) -> Ride:
    return new_ride(
        ride_id=ride_id, robot_id=robot, client_request_id=f"req-{ride_id}", origin="0",
        destination="2", footprint_m2=0.5, priority=0, at=at,
    )  # fmt: skip


@pytest.fixture
async def sessions(empty_database_url: str) -> AsyncIterator[async_sessionmaker[AsyncSession]]:
    await upgrade_database(empty_database_url)
    engine = create_engine(empty_database_url)
    maker = create_sessionmaker(engine)
    async with maker() as session:
        session.add(RobotRow(id="amr-1", name="amr-1", footprint_m2=0.5))
        await session.commit()
    try:
        yield maker
    finally:
        await engine.dispose()


async def _stored(maker: async_sessionmaker[AsyncSession], ride_id: str) -> Ride | None:
    async with maker() as session:
        return await rides.get_ride(session, ride_id)


async def test_a_ride_the_database_refuses_does_not_block_the_others(sessions) -> None:
    announced: list[str] = []
    outbox = Outbox(sessions, on_stored=lambda ride: announced.append(ride.id))
    outbox.remember([])  # as the engine does at start (PostgreSQL then saves in one statement)
    good = outbox.add([_ride("good-1")])
    bad = outbox.add([_ride("ghost-1", robot="ghost")])  # no such robot: a foreign key says no
    await outbox.flush()
    await good
    with pytest.raises(NotStored) as refused:
        await bad
    assert not refused.value.transient
    assert "ride ghost-1: IntegrityError" in str(refused.value)
    assert outbox.failed.keys() == {"ghost-1"}
    # what comes after is stored as ever, and only stored changes were announced
    later = outbox.add([_ride("good-2")])
    await outbox.flush()
    await later
    assert announced == ["good-1", "good-2"]
    assert (await _stored(sessions, "good-1")) is not None
    assert (await _stored(sessions, "good-2")) is not None
    assert (await _stored(sessions, "ghost-1")) is None


@pytest.mark.postgres
async def test_a_nul_character_in_one_ride_blocks_no_other_on_postgresql(
    sessions, empty_database_url: str
) -> None:
    if not empty_database_url.startswith("postgresql"):
        pytest.skip("SQLite stores NUL characters")
    outbox = Outbox(sessions, on_stored=lambda ride: None)
    outbox.remember([])
    first = _ride("r-1")
    outbox.add([first])
    await outbox.flush()
    cancelled = advance(first, RideEvent.accept, at=first.requested_at + 1, actor="x", cause="ok")
    cancelled = advance(
        cancelled, RideEvent.cancel, at=first.requested_at + 2, actor="x", cause="a\u0000b"
    )
    refused = outbox.add([cancelled])
    other = outbox.add([_ride("r-2")])
    await outbox.flush()
    await other
    with pytest.raises(NotStored, match="ride r-1: DataError"):
        await refused
    assert (await _stored(sessions, "r-1")).state == "requested"  # the last stored state
    assert (await _stored(sessions, "r-2")) is not None


@contextlib.asynccontextmanager
async def _on_a_database_that_is_down(
    sessions: async_sessionmaker[AsyncSession], *, backoff_s: float
) -> AsyncIterator[tuple[Outbox, Callable[[], None]]]:
    """An outbox whose database is down (nothing listens on its port), and the call that
    brings it back (`sessions`)."""
    down = create_engine("postgresql+asyncpg://postgres@127.0.0.1:9/nothing-listens-here")
    current = {"maker": create_sessionmaker(down)}
    outbox = Outbox(
        lambda: current["maker"](),  # type: ignore[arg-type,return-value]
        on_stored=lambda ride: None,
        backoff_initial_s=backoff_s,
        backoff_max_s=0.05,
    )

    def answers() -> None:
        current["maker"] = sessions

    try:
        yield outbox, answers
    finally:
        await down.dispose()


async def test_while_the_database_is_down_nothing_is_lost_and_nothing_is_acknowledged(
    sessions,
) -> None:
    async with _on_a_database_that_is_down(sessions, backoff_s=0.01) as (outbox, answers):
        writer = asyncio.create_task(outbox.run())
        try:
            receipt = outbox.add([_ride("r-1")])
            await asyncio.sleep(0.2)
            assert not receipt.done()  # not stored, so not acknowledged
            assert outbox.last_error is not None and "refused" in outbox.last_error.lower()
            assert outbox.pending == 0  # the batch is in the writer's hands, retried
            answers()  # the database answers again
            async with asyncio.timeout(5):
                await receipt
            assert outbox.last_error is None
            assert (await _stored(sessions, "r-1")) is not None
        finally:
            writer.cancel()
            await asyncio.gather(writer, return_exceptions=True)


async def test_stopped_while_the_database_is_down_it_keeps_the_batch_and_stops_in_time(
    sessions,
) -> None:
    """Cancelled while it waits to retry, the writer keeps the batch for the last flush; the
    last flush (`drain`) gives up in its bound, unacknowledged, and a later one stores it."""
    async with _on_a_database_that_is_down(sessions, backoff_s=0.05) as (outbox, answers):
        writer = asyncio.create_task(outbox.run())
        receipt = outbox.add([_ride("d-1")])
        await asyncio.sleep(0.2)  # it failed, and waits to retry
        writer.cancel()
        await asyncio.gather(writer, return_exceptions=True)
        assert outbox.pending == 1  # kept, not dropped
        async with asyncio.timeout(2):
            await outbox.drain(within_s=0.3)  # the database is still down: it stops anyway
        assert outbox.pending == 1 and not receipt.done()
        answers()
        await outbox.drain(within_s=5)
        assert outbox.pending == 0 and receipt.done() and receipt.exception() is None
        assert (await _stored(sessions, "d-1")) is not None


def _lifecycle(ride_id: str) -> list[Ride]:
    """A ride's versions from its request to its end, each a step the outbox is given."""
    at = 1_700_000_000.0
    versions = [_ride(ride_id, at=at)]
    for n, event in enumerate((RideEvent.accept, RideEvent.cancel), start=1):
        versions.append(
            advance(
                versions[-1],
                event,
                at=at + n + 0.25,
                actor="robot:amr-1",
                cause=f"step {n}",
                detail={"step": n, "note": "ü"},
            )
        )
    return versions


async def test_both_ways_of_saving_store_the_same_rides(sessions, empty_database_url) -> None:
    """The outbox's save (one statement on PostgreSQL, a transaction in the writer thread on a
    SQLite file) and `save_rides` on a session store the same rows, history and version."""
    outbox = Outbox(sessions, on_stored=lambda ride: None)
    outbox.remember([])
    by_outbox, by_session = _lifecycle("o-1"), _lifecycle("s-1")
    for n, version in enumerate(by_outbox):
        outbox.add([version, _ride(f"o-new-{n}")])  # a new ride and a changed one together
        await outbox.flush()
    for n, version in enumerate(by_session):
        async with sessions() as session:
            await rides.save_rides(session, [version, _ride(f"s-new-{n}")])
            await session.commit()
    assert not outbox.failed
    a, b = await _stored(sessions, "o-1"), await _stored(sessions, "s-1")
    assert a is not None and b is not None
    assert a.history == by_outbox[-1].history and a.state.value == "cancelled"
    assert dataclasses.replace(a, id="s-1", client_request_id="req-s-1") == b
    async with sessions() as session:
        versions = await session.execute(
            select(RideRow.id, RideRow.version).where(RideRow.id.in_(["o-1", "s-1"]))
        )
        assert dict(versions.all()) == {"o-1": 3, "s-1": 3}
        # as the database holds them (SQLite compares its times as text): the same values
        # (the JSON details are compared parsed, in the rides above)
        raw = {}
        for ride_id in ("o-1", "s-1"):
            ride_row = await session.execute(
                text("SELECT created_at, updated_at, robot_at_hall, footprint_m2 FROM rides "
                     "WHERE id = :id"), {"id": ride_id},
            )  # fmt: skip
            moves = await session.execute(
                text("SELECT seq, at, cause FROM ride_transitions WHERE ride_id = :id "
                     "ORDER BY seq"), {"id": ride_id},
            )  # fmt: skip
            raw[ride_id] = (ride_row.one(), moves.all())
        assert raw["o-1"] == raw["s-1"]


@pytest.mark.postgres
async def test_a_fenced_save_writes_nothing_and_is_retried_unacknowledged(
    sessions, empty_database_url
) -> None:
    if not empty_database_url.startswith("postgresql"):
        pytest.skip("replicas (and their fence) are PostgreSQL's")

    class Over:
        sql, params, over = "SELECT 1 WHERE false", {}, "term 1 of site is over"

        async def __call__(self, session: AsyncSession) -> None:
            raise AssertionError("PostgreSQL checks the fence in its one statement")

    outbox = Outbox(
        sessions, on_stored=lambda ride: None, fence=Over(), backoff_initial_s=0.01,
        backoff_max_s=0.05,
    )  # fmt: skip
    outbox.remember([])
    receipt = outbox.add([_ride("f-1")])
    writer = asyncio.create_task(outbox.run())
    try:
        await asyncio.sleep(0.2)
        assert not receipt.done()  # never acknowledged
        assert outbox.last_error is not None and "term 1 of site is over" in outbox.last_error
        assert outbox.last_error.startswith(Fenced.__name__)
    finally:
        writer.cancel()
        await asyncio.gather(writer, return_exceptions=True)
    assert await _stored(sessions, "f-1") is None


@pytest.mark.postgres
async def test_a_batch_of_other_rides_is_stored_beside_a_slow_one_and_answered_after_it(
    sessions, empty_database_url
) -> None:
    """On PostgreSQL a batch none of whose rides is being stored does not wait for the
    statement before it: it is stored at once, beside it. Its receipt and its announcement
    still come after the earlier batch's, and a batch holding a ride being stored waits."""
    if not empty_database_url.startswith("postgresql"):
        pytest.skip("batches are stored side by side on PostgreSQL")
    announced: list[tuple[str, int]] = []
    outbox = Outbox(sessions, on_stored=lambda r: announced.append((r.id, len(r.history))))
    outbox.remember([])
    slow, accepted, cancelled = _lifecycle("slow-1")
    outbox.add([slow])
    await outbox.flush()
    announced.clear()
    async with sessions() as blocker:  # another transaction holds the slow ride's row
        await blocker.execute(text("SELECT 1 FROM rides WHERE id = 'slow-1' FOR UPDATE"))
        writer = asyncio.create_task(outbox.run())
        try:
            first = outbox.add([accepted])  # waits for the row lock
            await asyncio.sleep(0.1)
            other = outbox.add([_ride("other-1")])
            await wait_for(lambda: _stored(sessions, "other-1"), within_s=5)
            again = outbox.add([cancelled])  # the slow ride again: waits for the first batch
            await asyncio.sleep(0.2)
            assert not first.done() and not other.done() and not again.done()
            assert announced == []  # in order: nothing before the first batch
            stored = await _stored(sessions, "slow-1")
            assert stored is not None and len(stored.history) == 1
        finally:
            await blocker.rollback()  # the first batch goes on
        try:
            async with asyncio.timeout(5):
                await asyncio.gather(first, other, again)
        finally:
            writer.cancel()
            await asyncio.gather(writer, return_exceptions=True)
    assert announced == [("slow-1", 2), ("other-1", 1), ("slow-1", 3)]
    stored = await _stored(sessions, "slow-1")
    assert stored is not None and stored.history == cancelled.history
    assert not outbox.failed and outbox.pending == 0


def _sqlite_file(url: str) -> str:
    if not url.startswith("sqlite"):
        pytest.skip("the writer thread is a SQLite file's")
    return str(make_url(url).database)


async def test_a_batch_committed_while_stopping_is_answered_and_not_stored_again(
    sessions, empty_database_url
) -> None:
    """Stopped while its thread runs a transaction, the outbox waits for its outcome: the
    batch it committed is announced and acknowledged, and the last flush stores it no more."""
    blocker = sqlite3.connect(_sqlite_file(empty_database_url), isolation_level=None)
    announced: list[str] = []
    outbox = Outbox(sessions, on_stored=lambda ride: announced.append(ride.id))
    outbox.remember([])
    try:
        blocker.execute("BEGIN IMMEDIATE")  # another writer holds the lock: the thread waits
        receipt = outbox.add(_lifecycle("c-1"))  # requested, accepted, cancelled
        writer = asyncio.create_task(outbox.run())
        await asyncio.sleep(0.3)
        writer.cancel()
        await asyncio.sleep(0.2)
        assert not writer.done()  # waiting for the thread
        blocker.execute("COMMIT")
        with pytest.raises(asyncio.CancelledError):
            await writer
        assert receipt.done() and receipt.exception() is None
        assert announced == ["c-1"] * 3 and outbox.pending == 0
        await outbox.flush()  # the engine's last flush: nothing is left to store
        assert not outbox.failed
        stored = await _stored(sessions, "c-1")
        assert stored is not None and stored.history == _lifecycle("c-1")[-1].history
    finally:
        blocker.close()
        await outbox.aclose()


async def test_the_writer_thread_and_other_writers_never_lock_each_other_out(
    sessions, empty_database_url
) -> None:
    """Transactions that read and then write on the engine's connection, while the writer
    thread commits rides on its own: each waits for the other's lock, none is refused."""
    _sqlite_file(empty_database_url)
    outbox = Outbox(sessions, on_stored=lambda ride: None)
    outbox.remember([])
    writer = asyncio.create_task(outbox.run())

    async def register(i: int) -> None:
        async with sessions() as session:
            if await session.get(RobotRow, f"amr-{i + 2}") is None:  # a read, then a write
                session.add(RobotRow(id=f"amr-{i + 2}", name="r", footprint_m2=0.5))
                await asyncio.sleep(0.02)  # the thread commits meanwhile
                await session.commit()

    async def ride(i: int) -> None:
        await outbox.add([_ride(f"w-{i}")])

    try:
        await asyncio.gather(*(register(i) for i in range(40)), *(ride(i) for i in range(40)))
        assert not outbox.failed
        async with sessions() as session:
            assert len((await session.scalars(select(RobotRow.id))).all()) == 41
            assert len((await session.scalars(select(RideRow.id))).all()) == 40
    finally:
        writer.cancel()
        await asyncio.gather(writer, return_exceptions=True)
        await outbox.aclose()
