"""/api/v1/robots: register robots (and get their token), list them, heartbeat."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, status
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.api_types import RobotIdPath
from broker.audit.service import record
from broker.auth.authenticator import Authenticator
from broker.auth.dependencies import (
    get_authenticator,
    get_reader,
    get_readers,
    get_session,
    require_operator,
    require_robot_or_operator,
)
from broker.auth.service import Principal, authorize_robot, create_credential, principal_of
from broker.engine import Engine
from broker.errors import ERROR_RESPONSES, Conflict
from broker.events import EventBus
from broker.rides.schemas import RideOut
from broker.rides.service import to_datetime
from broker.robots import service as robots
from broker.robots.models import RobotRow
from broker.robots.schemas import (
    AlertIn,
    AlertOut,
    HeartbeatOut,
    RobotCreate,
    RobotCreated,
    RobotOut,
)
from broker.robots.service import registered_robot
from broker.state import get_bus, get_engine

router = APIRouter(prefix="/robots", tags=["robots"], responses=ERROR_RESPONSES)

Session = Annotated[AsyncSession, Depends(get_session)]
Reader = Annotated[AsyncSession, Depends(get_reader)]
Readers = Annotated[async_sessionmaker[AsyncSession], Depends(get_readers)]  # read on demand
Broker = Annotated[Engine, Depends(get_engine)]


def _out(row: RobotRow, engine: Engine) -> RobotOut:
    lease, active = engine.robot(row.id)
    return RobotOut(
        id=row.id,
        name=row.name,
        footprint_m2=row.footprint_m2,
        registered_at=row.registered_at,
        last_heartbeat_at=row.last_heartbeat_at,
        lease_expires_at=to_datetime(lease) if lease else None,
        active_ride=RideOut.of(active) if active else None,
    )


@router.post("", status_code=status.HTTP_201_CREATED, response_model=RobotCreated)
async def register_robot(
    body: RobotCreate,
    readers: Readers,
    session: Session,
    engine: Broker,
    principal: Annotated[Principal, Depends(require_operator("operator"))],
    authenticator: Annotated[Authenticator, Depends(get_authenticator)],
) -> RobotCreated:
    # looked up on a reader: the writer's one transaction is then the three inserts alone
    # (SQLite: one connection for every writer, each statement a hop through the loop)
    async with readers() as reader:
        if await reader.get(RobotRow, body.id) is not None:
            raise Conflict(f"robot {body.id!r} is already registered")
    robot = RobotRow(id=body.id, name=body.name or body.id, footprint_m2=body.footprint_m2)
    session.add(robot)
    try:
        credential, token = await create_credential(
            session, kind="robot", subject=body.id, role="robot"
        )
    except IntegrityError:  # registered meanwhile, by a request that passed the check too
        raise Conflict(f"robot {body.id!r} is already registered") from None
    await record(
        session,
        actor=f"operator:{principal.subject}",
        action="robot.register",
        target=body.id,
        detail={"footprint_m2": body.footprint_m2},
    )
    await session.commit()
    authenticator.learn(token, principal_of(credential, footprint_m2=robot.footprint_m2))
    return RobotCreated(robot=_out(robot, engine), token=token)


@router.get("", response_model=list[RobotOut])
async def list_robots(
    session: Reader,
    engine: Broker,
    _: Annotated[Principal, Depends(require_operator("viewer"))],
) -> list[RobotOut]:
    rows = await session.scalars(select(RobotRow).order_by(RobotRow.id))
    return [_out(row, engine) for row in rows]


@router.get("/{robot_id}", response_model=RobotOut)
async def get_robot(
    robot_id: RobotIdPath,
    session: Reader,
    engine: Broker,
    principal: Annotated[Principal, Depends(require_robot_or_operator("viewer"))],
) -> RobotOut:
    authorize_robot(principal, robot_id=robot_id, operator_role="viewer")
    return _out(await registered_robot(session, robot_id), engine)


@router.post("/{robot_id}/heartbeat", response_model=HeartbeatOut)
async def heartbeat(
    robot_id: RobotIdPath,
    readers: Readers,
    engine: Broker,
    principal: Annotated[Principal, Depends(require_robot_or_operator("admin"))],
) -> HeartbeatOut:
    lease, active = await robots.heartbeat(engine, readers, principal, robot_id)
    return HeartbeatOut(
        robot_id=robot_id,
        lease_expires_at=to_datetime(lease),
        active_ride=RideOut.of(active) if active else None,
    )


@router.post("/{robot_id}/alerts", status_code=status.HTTP_201_CREATED, response_model=AlertOut)
async def raise_alert(
    robot_id: RobotIdPath,
    body: AlertIn,
    session: Session,
    bus: Annotated[EventBus, Depends(get_bus)],
    principal: Annotated[Principal, Depends(require_robot_or_operator("admin"))],
) -> AlertOut:
    """A robot's alert for the operators: in the audit log and on the event stream."""
    return await robots.raise_alert(bus, session, principal, robot_id, body)
