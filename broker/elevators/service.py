"""Elevators in the database: what survives a restart (the operating mode, and its audit;
what each car's floor estimator learnt)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime
from typing import TYPE_CHECKING, Any

from sqlalchemy import select
from sqlalchemy.ext.asyncio import AsyncSession

if TYPE_CHECKING:
    from broker.engine import Engine
    from broker.snapshots import CarSnapshot

from broker.audit.service import record
from broker.core.car import Mode
from broker.elevators.models import CarModelRow, ElevatorRow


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


async def release_holds(
    engine: Engine, session: AsyncSession, *, elevator_id: str, actor: str
) -> CarSnapshot:
    """End every door hold at the car's stop (`Engine.release_holds`), and write who did it
    and whose holds ended in the audit log (committed). The car after."""
    released, view = await engine.release_holds(elevator_id=elevator_id, actor=actor)
    await record(
        session,
        actor=actor,
        action="elevator.release_holds",
        target=elevator_id,
        detail={"rides": released},
    )
    await session.commit()
    return view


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


@dataclass(frozen=True, slots=True)
class CarModel:
    """A car's learnt model as stored: `broker.core.learnt.learnt(...)` and its last verified
    floor, in wall time."""

    model: dict[str, Any]
    floor: str | None
    verified_at: datetime | None


async def save_car_models(session: AsyncSession, models: Mapping[str, CarModel]) -> None:
    """Store each car's model, replacing the one stored before (not committed)."""
    for elevator_id, car in models.items():
        row = await session.get(CarModelRow, elevator_id)
        if row is None:
            row = CarModelRow(elevator_id=elevator_id)
            session.add(row)
        row.model, row.floor, row.verified_at = car.model, car.floor, car.verified_at


async def load_car_models(session: AsyncSession) -> dict[str, CarModel]:
    """Every stored car model, by elevator id."""
    rows = await session.scalars(select(CarModelRow))
    return {r.elevator_id: CarModel(r.model, r.floor, r.verified_at) for r in rows}
