"""/api/v1/rides: ask for a ride, follow it, report progress and observations, cancel."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Query, Response, status
from pydantic import AwareDatetime
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.api_types import ElevatorIdQuery, MaxOffset, RideIdPath, RobotIdQuery
from broker.auth.dependencies import get_reader, get_readers, get_writer, require_robot_or_operator
from broker.auth.service import Principal, authorize_robot
from broker.core.ride import RideState
from broker.engine import Engine
from broker.errors import ERROR_RESPONSES
from broker.rides import actions, service
from broker.rides.schemas import CancelIn, ObservationIn, ProgressIn, RideCreate, RideOut
from broker.state import get_engine

router = APIRouter(prefix="/rides", tags=["rides"], responses=ERROR_RESPONSES)

Session = Annotated[AsyncSession, Depends(get_reader)]  # the rides routes read; a cancel
Writer = Annotated[async_sessionmaker[AsyncSession], Depends(get_writer)]  # writes its audit
Readers = Annotated[async_sessionmaker[AsyncSession], Depends(get_readers)]  # read on demand
Broker = Annotated[Engine, Depends(get_engine)]
Viewer = Annotated[Principal, Depends(require_robot_or_operator("viewer"))]
Operator = Annotated[Principal, Depends(require_robot_or_operator("operator"))]


@router.post("", status_code=status.HTTP_201_CREATED, response_model=RideOut)
async def create_ride(
    body: RideCreate, response: Response, readers: Readers, engine: Broker, principal: Operator
) -> RideOut:
    ride, created = await actions.request(engine, readers, principal, body)
    if not created:
        response.status_code = status.HTTP_200_OK
    return RideOut.of(ride)


@router.get("", response_model=list[RideOut])
async def list_rides(
    session: Session,
    principal: Viewer,
    robot_id: RobotIdQuery = None,
    elevator_id: ElevatorIdQuery = None,
    state: Annotated[list[RideState] | None, Query(max_length=len(RideState))] = None,
    active: bool | None = None,
    since: Annotated[AwareDatetime | None, Query(description="requested at or after")] = None,
    until: Annotated[AwareDatetime | None, Query(description="requested before")] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MaxOffset)] = 0,
) -> list[RideOut]:
    if principal.is_robot:
        authorize_robot(principal, robot_id=robot_id or principal.subject, operator_role="viewer")
        robot_id = principal.subject
    found = await service.list_rides(
        session,
        robot_id=robot_id,
        elevator_id=elevator_id,
        states=state or (),
        active=active,
        since=since,
        until=until,
        limit=limit,
        offset=offset,
    )
    return [RideOut.of(r) for r in found]


@router.get("/{ride_id}", response_model=RideOut)
async def get_ride(ride_id: RideIdPath, engine: Broker, principal: Viewer) -> RideOut:
    return RideOut.of(await actions.read(engine, principal, ride_id), history=True)


@router.post("/{ride_id}/cancel", response_model=RideOut)
async def cancel_ride(
    ride_id: RideIdPath, body: CancelIn, writer: Writer, engine: Broker, principal: Viewer
) -> RideOut:
    return RideOut.of(await actions.cancel(engine, writer, principal, ride_id, body))


@router.post("/{ride_id}/progress", response_model=RideOut)
async def report_progress(
    ride_id: RideIdPath, body: ProgressIn, engine: Broker, principal: Viewer
) -> RideOut:
    return RideOut.of(await actions.progress(engine, principal, ride_id, body))


@router.post("/{ride_id}/observations", response_model=RideOut)
async def report_observation(
    ride_id: RideIdPath, body: ObservationIn, engine: Broker, principal: Viewer
) -> RideOut:
    return RideOut.of(await actions.observe(engine, principal, ride_id, body))
