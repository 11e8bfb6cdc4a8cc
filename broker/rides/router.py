"""/api/v1/rides: ask for a ride, follow it, report progress and observations, cancel."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Query, Response, status
from sqlalchemy.ext.asyncio import AsyncSession

from broker.auth.dependencies import get_session, require_robot_or_operator
from broker.auth.exceptions import Forbidden
from broker.auth.service import Principal, authorize_robot
from broker.core.errors import IllegalTransition, RequestConflict
from broker.core.inputs import Progress
from broker.core.ride import Ride, RideState
from broker.engine import Engine
from broker.errors import InvalidInput, NotFound
from broker.rides import service
from broker.rides.schemas import CancelIn, ObservationIn, ProgressIn, RideCreate, RideOut
from broker.robots.service import registered_robot
from broker.state import get_engine

router = APIRouter(prefix="/rides", tags=["rides"])

Session = Annotated[AsyncSession, Depends(get_session)]
Broker = Annotated[Engine, Depends(get_engine)]
Viewer = Annotated[Principal, Depends(require_robot_or_operator("viewer"))]
Operator = Annotated[Principal, Depends(require_robot_or_operator("operator"))]


async def _active_ride(
    session: AsyncSession, engine: Engine, ride_id: str, principal: Principal, *, action: str
) -> Ride:
    """A ride that can still change; an ended one answers 409 with its final state."""
    ride = await _ride(session, engine, ride_id, principal)
    if ride.terminal:
        raise IllegalTransition(ride_id=ride.id, state=ride.state, event=action)
    return ride


async def _ride(session: AsyncSession, engine: Engine, ride_id: str, principal: Principal) -> Ride:
    ride = engine.dispatcher.rides.get(ride_id) or await service.get_ride(session, ride_id)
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
    robot = await registered_robot(session, robot_id)
    existing = await service.find_by_request(
        session, robot_id=robot_id, client_request_id=body.client_request_id
    )
    if existing is not None:
        if (existing.origin, existing.destination) != (body.origin, body.destination):
            raise RequestConflict(body.client_request_id)
        response.status_code = status.HTTP_200_OK
        live = engine.dispatcher.rides.get(existing.id)
        if live is not None and body.at_hall and not live.robot_at_hall:
            # a re-send that now says the robot is at the hall says what at_hall would
            await engine.step(
                lambda now: engine.dispatcher.progress(
                    ride_id=live.id, robot_id=robot_id, progress=Progress.at_hall, now=now
                )
            )
            live = engine.dispatcher.rides.get(existing.id, live)
        return RideOut.of(live or existing)
    created: list[Ride] = []

    def request(now: float):
        ride, effects = engine.dispatcher.request(
            robot_id=robot_id,
            client_request_id=body.client_request_id,
            origin=body.origin,
            destination=body.destination,
            footprint_m2=body.footprint_m2 or robot.footprint_m2,
            priority=body.priority,
            at_hall=body.at_hall,
            now=now,
        )
        created.append(ride)
        return effects

    effects = await engine.step(request)
    ride = created[0]
    if not any(getattr(e, "ride", None) is not None and e.ride.id == ride.id for e in effects):
        response.status_code = status.HTTP_200_OK  # re-sent while still active
    return RideOut.of(engine.dispatcher.rides.get(ride.id, ride))


@router.get("", response_model=list[RideOut])
async def list_rides(
    session: Session,
    principal: Viewer,
    robot_id: str | None = None,
    elevator_id: str | None = None,
    state: Annotated[list[RideState] | None, Query()] = None,
    active: bool | None = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0)] = 0,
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
async def get_ride(ride_id: str, session: Session, engine: Broker, principal: Viewer) -> RideOut:
    return RideOut.of(await _ride(session, engine, ride_id, principal), history=True)


@router.post("/{ride_id}/cancel", response_model=RideOut)
async def cancel_ride(
    ride_id: str, body: CancelIn, session: Session, engine: Broker, principal: Operator
) -> RideOut:
    ride = await _active_ride(session, engine, ride_id, principal, action="cancel")
    if not principal.is_robot and not principal.allows("operator"):
        raise Forbidden("role 'operator' or higher needed")
    actor = f"{principal.kind}:{principal.subject}"
    await engine.step(
        lambda now: engine.dispatcher.cancel(
            ride_id=ride.id, actor=actor, now=now, reason=body.reason
        )
    )
    return RideOut.of(await service.get_ride(session, ride.id) or ride)


@router.post("/{ride_id}/progress", response_model=RideOut)
async def report_progress(
    ride_id: str, body: ProgressIn, session: Session, engine: Broker, principal: Viewer
) -> RideOut:
    ride = await _ride(session, engine, ride_id, principal)
    _robot_only(principal, ride)
    if ride.state is RideState.completed and body.progress is Progress.exited:
        return RideOut.of(ride)  # a re-sent report of what ended the ride
    ride = await _active_ride(session, engine, ride_id, principal, action=body.progress)
    await engine.step(
        lambda now: engine.dispatcher.progress(
            ride_id=ride.id, robot_id=principal.subject, progress=body.progress, now=now
        )
    )
    return RideOut.of(
        engine.dispatcher.rides.get(ride.id) or await service.get_ride(session, ride.id) or ride
    )


@router.post("/{ride_id}/observations", response_model=RideOut)
async def report_observation(
    ride_id: str, body: ObservationIn, session: Session, engine: Broker, principal: Viewer
) -> RideOut:
    _robot_only(principal, await _ride(session, engine, ride_id, principal))
    ride = await _active_ride(session, engine, ride_id, principal, action=body.observation)
    await engine.step(
        lambda now: engine.dispatcher.observe(
            ride_id=ride.id,
            robot_id=principal.subject,
            observation=body.observation,
            value=body.value,
            now=now,
        )
    )
    return RideOut.of(
        engine.dispatcher.rides.get(ride.id) or await service.get_ride(session, ride.id) or ride
    )
