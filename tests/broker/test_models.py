"""The tables round-trip on both back-ends, with their constraints and aware UTC timestamps."""

from __future__ import annotations

import uuid
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import pytest
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError, StatementError
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker
from sqlalchemy.orm.exc import StaleDataError

from broker.audit.models import AuditRow
from broker.audit.service import record
from broker.db import create_engine
from broker.elevators.models import ElevatorRow
from broker.rides.models import RideRow, RideTransitionRow
from broker.robots.models import RobotRow


def _ride(robot_id: str = "r1", client_request_id: str = "req-1", **kw: object) -> RideRow:
    values: dict[str, object] = {
        "id": str(uuid.uuid4()),
        "robot_id": robot_id,
        "client_request_id": client_request_id,
        "origin": "1",
        "destination": "3",
        "state": "requested",
        "footprint_m2": 0.5,
    }
    values.update(kw)
    return RideRow(**values)


async def _robot(session: AsyncSession, robot_id: str = "r1") -> RobotRow:
    robot = RobotRow(id=robot_id, name=f"robot {robot_id}", footprint_m2=0.42)
    session.add(robot)
    await session.commit()
    return robot


async def test_robot_and_elevator_round_trip(session: AsyncSession) -> None:
    await _robot(session)
    session.add(ElevatorRow(id="E1"))
    await session.commit()
    session.expunge_all()

    robot = await session.get(RobotRow, "r1")
    elevator = await session.get(ElevatorRow, "E1")
    assert robot is not None and elevator is not None
    assert (robot.name, robot.footprint_m2, robot.last_heartbeat_at) == ("robot r1", 0.42, None)
    assert (elevator.mode, elevator.mode_reason) == ("normal", None)


async def test_timestamps_come_back_aware_utc(session: AsyncSession) -> None:
    robot = await _robot(session)
    beat = datetime(2026, 3, 1, 14, 30, 5, 123456, tzinfo=timezone(timedelta(hours=2)))
    robot.last_heartbeat_at = beat
    await session.commit()
    session.expunge_all()

    loaded = await session.get(RobotRow, "r1")
    assert loaded is not None
    assert loaded.last_heartbeat_at == beat
    assert loaded.last_heartbeat_at is not None and loaded.last_heartbeat_at.tzinfo is UTC
    assert loaded.last_heartbeat_at.hour == 12
    assert loaded.registered_at.tzinfo is UTC
    assert abs(datetime.now(UTC) - loaded.registered_at) < timedelta(minutes=5)


async def test_naive_datetimes_are_refused(session: AsyncSession) -> None:
    await _robot(session)
    session.add(AuditRow(at=datetime(2026, 1, 1), actor="a", action="b", target="c"))
    with pytest.raises(StatementError, match="naive datetime"):
        await session.flush()


async def test_ride_round_trip_with_transitions_ordered_by_seq(session: AsyncSession) -> None:
    await _robot(session)
    session.add(ElevatorRow(id="E1"))
    ride = _ride(elevator_id="E1", priority=3)
    # appended out of order on purpose: the relationship orders by seq
    steps = [
        (2, "queued", "assigned", "assign"),
        (0, None, "requested", None),
        (1, "requested", "queued", "accept"),
    ]
    for seq, before, after, event in steps:
        ride.transitions.append(
            RideTransitionRow(
                seq=seq,
                from_state=before,
                to_state=after,
                event=event,
                cause="test",
                actor="scheduler",
                detail={"car": "E1", "n": seq},
            )
        )
    session.add(ride)
    await session.commit()
    ride_id = ride.id
    session.expunge_all()

    loaded = await session.get(RideRow, ride_id)
    assert loaded is not None
    assert (loaded.state, loaded.priority, loaded.elevator_id) == ("requested", 3, "E1")
    assert loaded.version == 1
    assert [t.seq for t in loaded.transitions] == [0, 1, 2]
    assert [t.to_state for t in loaded.transitions] == ["requested", "queued", "assigned"]
    assert [t.event for t in loaded.transitions] == [None, "accept", "assign"]
    assert loaded.transitions[2].detail == {"car": "E1", "n": 2}
    assert loaded.target is None
    assert loaded.transitions[0].at.tzinfo is UTC


async def test_version_counts_updates_and_detects_a_lost_race(
    session_factory: async_sessionmaker[AsyncSession],
) -> None:
    async with session_factory() as first:
        await _robot(first)
        ride = _ride()
        first.add(ride)
        await first.commit()
        assert ride.version == 1
        ride.state = "queued"
        await first.commit()
        assert ride.version == 2

        async with session_factory() as second:
            theirs = await second.get(RideRow, ride.id)
            assert theirs is not None
            theirs.state = "cancelled"
            await second.commit()

        ride.state = "assigned"  # first still believes version 2
        with pytest.raises(StaleDataError):
            await first.commit()


async def test_client_request_id_is_unique_per_robot(session: AsyncSession) -> None:
    await _robot(session, "r1")
    await _robot(session, "r2")
    session.add_all([_ride("r1", "req-1"), _ride("r2", "req-1"), _ride("r1", "req-2")])
    await session.commit()

    session.add(_ride("r1", "req-1"))
    with pytest.raises(IntegrityError):
        await session.commit()
    await session.rollback()
    count = len((await session.scalars(select(RideRow))).all())
    assert count == 3


async def test_seq_is_unique_per_ride(session: AsyncSession) -> None:
    await _robot(session)
    ride = _ride()
    session.add(ride)
    await session.commit()
    for _ in range(2):
        session.add(
            RideTransitionRow(
                ride_id=ride.id, seq=1, to_state="queued", event="e", cause="c", actor="a"
            )
        )
    with pytest.raises(IntegrityError):
        await session.commit()


async def test_foreign_keys_are_enforced(session: AsyncSession) -> None:
    session.add(_ride("ghost"))
    with pytest.raises(IntegrityError):
        await session.commit()


async def test_deleting_a_ride_deletes_its_transitions(session: AsyncSession) -> None:
    await _robot(session)
    ride = _ride()
    ride.transitions.append(
        RideTransitionRow(seq=1, to_state="queued", event="e", cause="c", actor="a")
    )
    session.add(ride)
    await session.commit()
    await session.delete(ride)
    await session.commit()
    assert (await session.scalars(select(RideTransitionRow))).all() == []


async def test_audit_record(session: AsyncSession) -> None:
    row = await record(
        session, actor="operator:alice", action="elevator.mode", target="E1", detail={"m": "x"}
    )
    await session.commit()
    session.expunge_all()
    loaded = await session.get(AuditRow, row.id)
    assert loaded is not None
    assert (loaded.actor, loaded.action, loaded.target, loaded.detail) == (
        "operator:alice",
        "elevator.mode",
        "E1",
        {"m": "x"},
    )
    assert loaded.at.tzinfo is UTC


async def test_each_test_starts_from_an_empty_database(session: AsyncSession) -> None:
    """The rolled-back outer transaction: commits of the other tests left nothing."""
    for model in (RobotRow, RideRow, RideTransitionRow, AuditRow, ElevatorRow):
        assert (await session.scalars(select(model))).all() == []


async def test_sqlite_engine_setup(tmp_path: Path) -> None:
    """A SQLite file gets its folder, WAL and foreign keys; in memory, one shared database."""
    url = f"sqlite+aiosqlite:///{tmp_path / 'deep' / 'er' / 'broker.db'}"
    engine = create_engine(url)
    try:
        async with engine.connect() as connection:
            mode = await connection.exec_driver_sql("PRAGMA journal_mode")
            assert mode.scalar() == "wal"
            keys = await connection.exec_driver_sql("PRAGMA foreign_keys")
            assert keys.scalar() == 1
        assert (tmp_path / "deep" / "er" / "broker.db").exists()
    finally:
        await engine.dispose()

    memory = create_engine("sqlite+aiosqlite://")
    try:
        async with memory.begin() as connection:
            await connection.exec_driver_sql("CREATE TABLE t (x INTEGER)")
        async with memory.connect() as connection:
            count = await connection.exec_driver_sql("SELECT count(*) FROM t")
            assert count.scalar() == 0
    finally:
        await memory.dispose()
