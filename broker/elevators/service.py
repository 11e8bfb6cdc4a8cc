"""Elevators in the database: the operating mode that survives a restart, and its audit."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.ext.asyncio import AsyncSession

from broker.audit.service import record
from broker.core.car import Mode
from broker.elevators.models import ElevatorRow


async def save_mode(
    session: AsyncSession, *, elevator_id: str, mode: Mode, reason: str, actor: str
) -> None:
    """Store the car's new mode and write who changed it from what, and why (not committed)."""
    row = await session.get(ElevatorRow, elevator_id)
    if row is None:
        row = ElevatorRow(id=elevator_id)
        session.add(row)
    previous = row.mode or Mode.normal.value
    row.mode, row.mode_reason = mode.value, reason or None
    await record(
        session,
        actor=actor,
        action="elevator.mode",
        target=elevator_id,
        detail={"from": previous, "to": mode.value, "reason": reason},
    )


async def load_modes(
    session: AsyncSession, elevator_ids: list[str]
) -> dict[str, tuple[Mode, str | None]]:
    """Each car's stored mode and its reason; a car new to the database gets a row, in normal
    mode (not committed)."""
    rows = {row.id: row for row in await session.scalars(select(ElevatorRow))}
    for elevator_id in elevator_ids:
        if elevator_id not in rows:
            rows[elevator_id] = ElevatorRow(id=elevator_id, mode=Mode.normal.value)
            session.add(rows[elevator_id])
    return {
        elevator_id: (Mode(rows[elevator_id].mode), rows[elevator_id].mode_reason)
        for elevator_id in elevator_ids
    }
