"""/api/v1/elevators: the cars' live state, their queues, and operating modes."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends
from sqlalchemy.ext.asyncio import AsyncSession

from broker.auth.dependencies import get_session, require_operator, require_robot_or_operator
from broker.auth.service import Principal
from broker.core.errors import UnknownElevator
from broker.elevators.schemas import ElevatorOut, ModeIn, QueueOut
from broker.elevators.service import save_mode
from broker.engine import Engine
from broker.live import LiveStore
from broker.rides.schemas import RideOut
from broker.state import get_engine, get_store

router = APIRouter(prefix="/elevators", tags=["elevators"])

Session = Annotated[AsyncSession, Depends(get_session)]
Broker = Annotated[Engine, Depends(get_engine)]
Store = Annotated[LiveStore, Depends(get_store)]
Anyone = Annotated[Principal, Depends(require_robot_or_operator("viewer"))]


@router.get("", response_model=list[ElevatorOut])
async def list_elevators(store: Store, _: Anyone) -> list[ElevatorOut]:
    cars = await store.cars()
    return [ElevatorOut.model_validate(view) for _, view in sorted(cars.items())]


@router.get("/{elevator_id}", response_model=ElevatorOut)
async def get_elevator(elevator_id: str, store: Store, _: Anyone) -> ElevatorOut:
    view = await store.car(elevator_id)
    if view is None:
        raise UnknownElevator(elevator_id)
    return ElevatorOut.model_validate(view)


@router.get("/{elevator_id}/queue", response_model=QueueOut)
async def get_queue(
    elevator_id: str,
    engine: Broker,
    _: Annotated[Principal, Depends(require_operator("viewer"))],
) -> QueueOut:
    dispatcher = engine.dispatcher
    if elevator_id not in dispatcher.cars:
        raise UnknownElevator(elevator_id)
    plan = dispatcher.queue(elevator_id)
    car = dispatcher.cars[elevator_id]
    ordered: dict[str, None] = {}
    for stop in plan:
        for ride_id in (*stop.pickups, *stop.dropoffs):
            ordered[ride_id] = None
    now = engine.clock()
    return QueueOut(
        elevator_id=elevator_id,
        plan=[
            {"floor": s.floor, "pickups": list(s.pickups), "dropoffs": list(s.dropoffs)}
            for s in plan
        ],
        rides=[RideOut.of(dispatcher.rides[r]) for r in ordered if r in dispatcher.rides],
        waiting=[
            RideOut.of(r)
            for r in dispatcher.waiting(now=now)
            if car.serves(r.origin, r.destination)
        ],
    )


@router.put("/{elevator_id}/mode", response_model=ElevatorOut)
async def set_mode(
    elevator_id: str,
    body: ModeIn,
    session: Session,
    engine: Broker,
    store: Store,
    principal: Annotated[Principal, Depends(require_operator("operator"))],
) -> ElevatorOut:
    if elevator_id not in engine.dispatcher.cars:
        raise UnknownElevator(elevator_id)
    actor = f"operator:{principal.subject}"
    await save_mode(
        session, elevator_id=elevator_id, mode=body.mode, reason=body.reason, actor=actor
    )
    await session.commit()
    await engine.step(
        lambda now: engine.dispatcher.set_mode(
            elevator_id=elevator_id, mode=body.mode, reason=body.reason, actor=actor, now=now
        )
    )
    view = await store.car(elevator_id)
    return ElevatorOut.model_validate(view)
