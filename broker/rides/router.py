"""/api/v1/rides: ask for a ride, follow it, report progress and observations, cancel."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Query, Response, status
from sqlalchemy.ext.asyncio import AsyncSession

from broker.api_types import ElevatorIdQuery, MaxOffset, RideIdPath, RobotIdQuery
from broker.auth.dependencies import get_reader, require_robot_or_operator
from broker.auth.exceptions import Forbidden
from broker.auth.service import Principal, authorize_robot
from broker.core.ride import Ride, RideState
from broker.engine import Engine
from broker.errors import ERROR_RESPONSES, InvalidInput, NotFound
from broker.rides import service
from broker.rides.schemas import CancelIn, ObservationIn, ProgressIn, RideCreate, RideOut
from broker.robots.service import registered_robot
from broker.state import get_engine

router = APIRouter(prefix="/rides", tags=["rides"], responses=ERROR_RESPONSES)

Session = Annotated[AsyncSession, Depends(get_reader)]  # the rides routes only read
Broker = Annotated[Engine, Depends(get_engine)]
Viewer = Annotated[Principal, Depends(require_robot_or_operator("viewer"))]
Operator = Annotated[Principal, Depends(require_robot_or_operator("operator"))]


async def _ride(engine: Engine, ride_id: str, principal: Principal) -> Ride:
    """The ride, live or ended, if this caller may see it (404 for everybody otherwise)."""
    ride = await engine.ride(ride_id)
    if ride is None:
        raise NotFound("ride", ride_id)
    authorize_robot(principal, robot_id=ride.robot_id, operator_role="viewer")
    return ride


def _robot_only(principal: Principal, ride: Ride) -> None:
    if not principal.is_robot:
        raise Forbidden("only the ride's robot reports its progress and observations")
    authorize_robot(principal, robot_id=ride.robot_id, operator_role="admin")


@router.post("", status_code=status.HTTP_201_CREATED, response_model=RideOut)
async def create_ride(
    body: RideCreate, response: Response, session: Session, engine: Broker, principal: Operator
) -> RideOut:
    robot_id = body.robot_id or (principal.subject if principal.is_robot else None)
    if robot_id is None:
        raise InvalidInput("robot_id", "required when an operator asks for a ride")
    authorize_robot(principal, robot_id=robot_id, operator_role="operator")
    footprint = principal.footprint_m2 if principal.subject == robot_id else None
    if footprint is None:  # an operator asking for a robot: it must be registered
        footprint = (await registered_robot(session, robot_id)).footprint_m2
        await session.close()  # no connection is held while the engine works
    ride, created = await engine.request_ride(
        robot_id=robot_id,
        client_request_id=body.client_request_id,
        origin=body.origin,
        destination=body.destination,
        footprint_m2=body.footprint_m2 or footprint,
        priority=body.priority,
        at_hall=body.at_hall,
    )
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
        limit=limit,
        offset=offset,
    )
    return [RideOut.of(r) for r in found]


@router.get("/{ride_id}", response_model=RideOut)
async def get_ride(ride_id: RideIdPath, engine: Broker, principal: Viewer) -> RideOut:
    return RideOut.of(await _ride(engine, ride_id, principal), history=True)


@router.post("/{ride_id}/cancel", response_model=RideOut)
async def cancel_ride(
    ride_id: RideIdPath, body: CancelIn, engine: Broker, principal: Viewer
) -> RideOut:
    await _ride(engine, ride_id, principal)
    if not principal.is_robot and not principal.allows("operator"):
        raise Forbidden("role 'operator' or higher needed")
    actor = f"{principal.kind}:{principal.subject}"
    return RideOut.of(await engine.cancel(ride_id=ride_id, actor=actor, reason=body.reason))


@router.post("/{ride_id}/progress", response_model=RideOut)
async def report_progress(
    ride_id: RideIdPath, body: ProgressIn, engine: Broker, principal: Viewer
) -> RideOut:
    _robot_only(principal, await _ride(engine, ride_id, principal))
    return RideOut.of(
        await engine.progress(ride_id=ride_id, robot_id=principal.subject, progress=body.progress)
    )


@router.post("/{ride_id}/observations", response_model=RideOut)
async def report_observation(
    ride_id: RideIdPath, body: ObservationIn, engine: Broker, principal: Viewer
) -> RideOut:
    _robot_only(principal, await _ride(engine, ride_id, principal))
    return RideOut.of(
        await engine.observe(
            ride_id=ride_id,
            robot_id=principal.subject,
            observation=body.observation,
            value=body.value,
        )
    )
