"""/api/v1/elevators: the cars' live state, their queues, and operating modes."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends
from sqlalchemy.ext.asyncio import AsyncSession

from broker.api_types import ElevatorIdPath
from broker.auth.dependencies import get_session, require_operator, require_robot_or_operator
from broker.auth.service import Principal
from broker.elevators.schemas import ElevatorOut, ModeIn, QueueOut, StopOut
from broker.elevators.service import release_holds, save_mode
from broker.engine import Engine
from broker.errors import ERROR_RESPONSES
from broker.rides.schemas import RideOut
from broker.state import get_engine

router = APIRouter(prefix="/elevators", tags=["elevators"], responses=ERROR_RESPONSES)

Session = Annotated[AsyncSession, Depends(get_session)]
Broker = Annotated[Engine, Depends(get_engine)]
Anyone = Annotated[Principal, Depends(require_robot_or_operator("viewer"))]


@router.get("", response_model=list[ElevatorOut])
async def list_elevators(engine: Broker, _: Anyone) -> list[ElevatorOut]:
    return [ElevatorOut.of(view) for view in engine.cars()]


@router.get("/{elevator_id}", response_model=ElevatorOut)
async def get_elevator(elevator_id: ElevatorIdPath, engine: Broker, _: Anyone) -> ElevatorOut:
    return ElevatorOut.of(engine.car(elevator_id))


@router.get("/{elevator_id}/queue", response_model=QueueOut)
async def get_queue(
    elevator_id: ElevatorIdPath,
    engine: Broker,
    _: Annotated[Principal, Depends(require_operator("viewer"))],
) -> QueueOut:
    engine.car(elevator_id)  # 404 for an unknown car
    plan, rides, waiting = engine.queue(elevator_id)
    return QueueOut(
        elevator_id=elevator_id,
        plan=[
            StopOut(floor=s.floor, pickups=list(s.pickups), dropoffs=list(s.dropoffs)) for s in plan
        ],
        rides=[RideOut.of(r) for r in rides],
        waiting=[RideOut.of(r) for r in waiting],
    )


@router.put("/{elevator_id}/mode", response_model=ElevatorOut)
async def set_mode(
    elevator_id: ElevatorIdPath,
    body: ModeIn,
    session: Session,
    engine: Broker,
    principal: Annotated[Principal, Depends(require_operator("operator"))],
) -> ElevatorOut:
    engine.car(elevator_id)  # 404 for an unknown car
    actor = f"operator:{principal.subject}"
    await save_mode(
        session, elevator_id=elevator_id, mode=body.mode, reason=body.reason, actor=actor
    )
    await session.commit()
    await session.close()
    view = await engine.set_mode(
        elevator_id=elevator_id, mode=body.mode, reason=body.reason, actor=actor
    )
    return ElevatorOut.of(view)


@router.post("/{elevator_id}/holds/release", response_model=ElevatorOut)
async def release_door_holds(
    elevator_id: ElevatorIdPath,
    session: Session,
    engine: Broker,
    principal: Annotated[Principal, Depends(require_operator("operator"))],
) -> ElevatorOut:
    engine.car(elevator_id)  # 404 for an unknown car
    view = await release_holds(
        engine, session, elevator_id=elevator_id, actor=f"operator:{principal.subject}"
    )
    return ElevatorOut.of(view)
