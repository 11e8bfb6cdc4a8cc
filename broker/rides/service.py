"""Rides in the database: the core's `Ride` saved with its whole history, and read back.

The dispatcher's clock is Unix time in seconds; rows store aware UTC datetimes.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import Connection, Table, bindparam, func, select, text, tuple_
from sqlalchemy.dialects.sqlite.pysqlite import SQLiteDialect_pysqlite
from sqlalchemy.ext.asyncio import AsyncConnection, AsyncSession

from broker.core.ride import TERMINAL, Ride, RideEvent, RideState, Transition
from broker.db import UTCDateTime
from broker.rides.models import RideRow, RideTransitionRow


def to_datetime(t: float) -> datetime:
    return datetime.fromtimestamp(t, UTC)


def to_seconds(when: datetime) -> float:
    return when.timestamp()


def _transition(row: RideTransitionRow) -> Transition:
    return Transition(
        seq=row.seq,
        from_state=RideState(row.from_state) if row.from_state else None,
        to_state=RideState(row.to_state),
        event=RideEvent(row.event) if row.event else None,
        at=to_seconds(row.at),
        actor=row.actor,
        cause=row.cause,
        detail=dict(row.detail or {}),
    )


def row_to_ride(row: RideRow) -> Ride:
    return Ride(
        id=row.id,
        robot_id=row.robot_id,
        client_request_id=row.client_request_id,
        origin=row.origin,
        destination=row.destination,
        footprint_m2=row.footprint_m2,
        priority=row.priority,
        requested_at=to_seconds(row.created_at),
        state=RideState(row.state),
        elevator_id=row.elevator_id,
        target=row.target or row.destination,
        robot_at_hall=row.robot_at_hall,
        failure_reason=row.failure_reason,
        history=tuple(_transition(t) for t in row.transitions),
    )


def _rows(
    rides: Sequence[Ride], stored: Mapping[str, int]
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[dict[str, Any]]]:
    """The rows a save writes: new rides, changed rides (keyed `ride`), new transitions."""
    new, changed, transitions = [], [], []
    for ride in rides:
        values = {
            "state": ride.state.value,
            "elevator_id": ride.elevator_id,
            "target": ride.target if ride.target != ride.destination else None,
            "robot_at_hall": ride.robot_at_hall,
            "failure_reason": ride.failure_reason,
            "updated_at": to_datetime(ride.history[-1].at),
        }
        if ride.id in stored:
            changed.append({"ride": ride.id, **values})
        else:
            new.append(
                {
                    "id": ride.id,
                    "robot_id": ride.robot_id,
                    "client_request_id": ride.client_request_id,
                    "origin": ride.origin,
                    "destination": ride.destination,
                    "footprint_m2": ride.footprint_m2,
                    "priority": ride.priority,
                    "created_at": to_datetime(ride.requested_at),
                    "version": 1,
                    **values,
                }
            )
        transitions += [
            {
                "ride_id": ride.id,
                "seq": record.seq,
                "from_state": record.from_state.value if record.from_state else None,
                "to_state": record.to_state.value,
                "event": record.event.value if record.event else None,
                "cause": record.cause[:500],
                "actor": record.actor,
                "at": to_datetime(record.at),
                "detail": record.detail,
            }
            for record in ride.history[stored.get(ride.id, 0) :]
        ]
    return new, changed, transitions


async def save_rides(
    session: AsyncSession, rides: Sequence[Ride], *, stored: Mapping[str, int] | None = None
) -> None:
    """Insert or update each ride and append the transitions the database does not have yet.

    A fixed number of statements whatever the number of rides (one executemany each for new
    rides, changed rides and new transitions): the outbox stores a whole batch of a busy fleet
    at once. `stored` is how many transitions of each ride the database holds (a ride not in it
    is new); the outbox keeps it. Without it, one query reads it.
    """
    if not rides:
        return
    if stored is None:
        counts = await session.execute(
            select(RideTransitionRow.ride_id, func.count())
            .where(RideTransitionRow.ride_id.in_([ride.id for ride in rides]))
            .group_by(RideTransitionRow.ride_id)
        )
        stored = {ride_id: count for ride_id, count in counts}
    new, changed, transitions = _rows(rides, stored)
    rides_table: Table = RideRow.__table__  # type: ignore[assignment]
    transitions_table: Table = RideTransitionRow.__table__  # type: ignore[assignment]
    if new:
        await session.execute(rides_table.insert(), new)
    if changed:
        await session.execute(
            rides_table.update()
            .where(rides_table.c.id == bindparam("ride"))
            .values(version=rides_table.c.version + 1),
            changed,
        )
    if transitions:
        await session.execute(transitions_table.insert(), transitions)


def sqlite_writes(rides: Sequence[Ride], *, stored: Mapping[str, int]) -> list[tuple[str, str]]:
    """`save_rides` for a SQLite file as statements and their one parameter each (`save_on`):
    each statement takes all its rows as one JSON array (`json_each`), so that the writer
    thread (`SqliteThread`) runs three statements for the whole batch instead of one step per
    row, each of which would wait for the interpreter lock again. Made on the event loop, so
    that the thread runs no Python between its statements."""
    new, changed, transitions = _rows(rides, stored)
    for row in changed:
        row["id"] = row.pop("ride")
    return [
        (statement, json.dumps(rows, default=_sqlite_time))
        for statement, rows in zip(_SQLITE_SAVE, (new, changed, transitions), strict=True)
        if rows
    ]


def save_on(connection: Connection, writes: Sequence[tuple[str, str]]) -> None:
    """Run `sqlite_writes` on a sync connection (in the writer thread)."""
    for statement, rows in writes:
        connection.exec_driver_sql(statement, (rows,))


_RIDE_VALUES = "state, elevator_id, target, robot_at_hall, failure_reason, updated_at"
_NEW_RIDE = f"id, robot_id, client_request_id, origin, destination, footprint_m2, priority, \
created_at, version, {_RIDE_VALUES}"
_TRANSITION = "ride_id, seq, from_state, to_state, event, cause, actor, at, detail"
_SAVE_AT_ONCE = f"""
WITH fence AS ({{fence}}),
new AS (
  INSERT INTO rides ({_NEW_RIDE})
  SELECT {_NEW_RIDE} FROM json_populate_recordset(NULL::rides, CAST(:new AS json))
  WHERE EXISTS (SELECT FROM fence) RETURNING 1),
changed AS (
  UPDATE rides AS r SET ({_RIDE_VALUES}, version) = (
    v.state, v.elevator_id, v.target, v.robot_at_hall, v.failure_reason, v.updated_at,
    r.version + 1)
  FROM json_populate_recordset(NULL::rides, CAST(:changed AS json)) AS v
  WHERE r.id = v.id AND EXISTS (SELECT FROM fence) RETURNING 1),
moves AS (
  INSERT INTO ride_transitions ({_TRANSITION})
  SELECT {_TRANSITION} FROM json_populate_recordset(NULL::ride_transitions, CAST(:moves AS json))
  WHERE EXISTS (SELECT FROM fence) RETURNING 1)
SELECT EXISTS (SELECT FROM fence)
"""
UNFENCED = "SELECT 1"


def _fields(columns: str) -> str:
    return ", ".join(f"json_extract(value, '$.{c}') AS {c}" for c in columns.split(", "))


_SQLITE_SAVE = (
    f"INSERT INTO rides ({_NEW_RIDE}) SELECT {_fields(_NEW_RIDE)} FROM json_each(?)",
    f"""UPDATE rides SET ({_RIDE_VALUES}, version) = (
  v.state, v.elevator_id, v.target, v.robot_at_hall, v.failure_reason, v.updated_at,
  rides.version + 1)
FROM (SELECT {_fields("id, " + _RIDE_VALUES)} FROM json_each(?)) AS v WHERE rides.id = v.id""",
    f"INSERT INTO ride_transitions ({_TRANSITION}) SELECT {_fields(_TRANSITION)} FROM json_each(?)",
)
_SQLITE = SQLiteDialect_pysqlite()
_SQLITE_TIME = UTCDateTime().dialect_impl(_SQLITE).bind_processor(_SQLITE)  # as SQLAlchemy stores


def _sqlite_time(value: object) -> str:
    if isinstance(value, datetime) and _SQLITE_TIME is not None:
        return str(_SQLITE_TIME(value))
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


async def save_rides_at_once(
    connection: AsyncConnection,
    rides: Sequence[Ride],
    *,
    stored: Mapping[str, int],
    fence: str = UNFENCED,
    fence_params: Mapping[str, object] | None = None,
) -> bool:
    """`save_rides` on PostgreSQL as one statement (on an autocommit `connection`, one round
    trip instead of BEGIN, three statements and COMMIT): the rows go as JSON arrays, one CTE
    each. `fence` is a query that yields a row while the writer may write (locking what it
    must); nothing is written, and False returned, when it yields none."""
    new, changed, transitions = _rows(rides, stored)
    for row in changed:
        row["id"] = row.pop("ride")
    params = {
        "new": json.dumps(new, default=_iso),
        "changed": json.dumps(changed, default=_iso),
        "moves": json.dumps(transitions, default=_iso),
        **(fence_params or {}),
    }
    held = await connection.execute(text(_SAVE_AT_ONCE.format(fence=fence)), params)
    return bool(held.scalar_one())


def _iso(value: object) -> str:
    if isinstance(value, datetime):
        return value.isoformat()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


async def get_ride(session: AsyncSession, ride_id: str) -> Ride | None:
    row = await session.get(RideRow, ride_id)
    return None if row is None else row_to_ride(row)


async def find_by_requests(
    session: AsyncSession, requests: Sequence[tuple[str, str]]
) -> dict[tuple[str, str], Ride]:
    """The stored rides of these (robot id, client request id) pairs, in one query."""
    rows = await session.scalars(
        select(RideRow).where(tuple_(RideRow.robot_id, RideRow.client_request_id).in_(requests))
    )
    return {(row.robot_id, row.client_request_id): row_to_ride(row) for row in rows}


async def active_rides(session: AsyncSession) -> list[Ride]:
    rows = await session.scalars(
        select(RideRow).where(RideRow.state.not_in([s.value for s in TERMINAL]))
    )
    return [row_to_ride(row) for row in rows]


async def ended_since(session: AsyncSession, since: datetime) -> list[tuple[str, float]]:
    """(id, Unix time it ended) of every ride that ended at `since` or later."""
    rows = await session.execute(
        select(RideRow.id, RideRow.updated_at).where(
            RideRow.state.in_([s.value for s in TERMINAL]), RideRow.updated_at >= since
        )
    )
    return [(ride_id, to_seconds(ended)) for ride_id, ended in rows]


async def list_rides(
    session: AsyncSession,
    *,
    robot_id: str | None = None,
    elevator_id: str | None = None,
    states: Sequence[RideState] = (),
    active: bool | None = None,
    since: datetime | None = None,
    until: datetime | None = None,
    limit: int = 100,
    offset: int = 0,
) -> list[Ride]:
    """Stored rides, newest first; `since` (inclusive) and `until` (exclusive) bound when
    they were requested."""
    query = select(RideRow).order_by(RideRow.created_at.desc(), RideRow.id)
    if since is not None:
        query = query.where(RideRow.created_at >= since)
    if until is not None:
        query = query.where(RideRow.created_at < until)
    if robot_id is not None:
        query = query.where(RideRow.robot_id == robot_id)
    if elevator_id is not None:
        query = query.where(RideRow.elevator_id == elevator_id)
    if states:
        query = query.where(RideRow.state.in_([s.value for s in states]))
    terminal = [s.value for s in TERMINAL]
    if active is True:
        query = query.where(RideRow.state.not_in(terminal))
    elif active is False:
        query = query.where(RideRow.state.in_(terminal))
    rows = await session.scalars(query.limit(limit).offset(offset))
    return [row_to_ride(row) for row in rows]


@dataclass(frozen=True, slots=True)
class Wait:
    """How long a ride waited for its car: from its request to its robot being told to enter
    (the last `board`, for a ride that boarded again after a crowded car)."""

    ride_id: str
    robot_id: str
    elevator_id: str
    requested_at: datetime
    boarded_at: datetime

    @property
    def wait_s(self) -> float:
        return (self.boarded_at - self.requested_at).total_seconds()


async def waits(session: AsyncSession, *, since: datetime) -> list[Wait]:
    """The waits of the rides that boarded at or after `since`, oldest boarding first."""
    boarded = func.max(RideTransitionRow.at).label("boarded_at")
    query = (
        select(RideRow.id, RideRow.robot_id, RideRow.elevator_id, RideRow.created_at, boarded)
        .join(RideTransitionRow, RideTransitionRow.ride_id == RideRow.id)
        .where(RideTransitionRow.to_state == RideState.boarding.value)
        .where(RideTransitionRow.at >= since)
        .where(RideRow.elevator_id.is_not(None))
        .group_by(RideRow.id, RideRow.robot_id, RideRow.elevator_id, RideRow.created_at)
        .order_by(boarded, RideRow.id)
    )
    rows = await session.execute(query)
    return [Wait(r.id, r.robot_id, r.elevator_id or "", r.created_at, r.boarded_at) for r in rows]
