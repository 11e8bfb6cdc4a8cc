"""Robots in the database, and a robot's heartbeat (for REST and zenoh alike)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.audit.service import record
from broker.auth.service import Principal, authorize_robot
from broker.core.ride import Ride
from broker.db import utcnow
from broker.errors import NotFound
from broker.robots.models import RobotRow
from broker.robots.schemas import AlertIn, AlertOut

if TYPE_CHECKING:
    from broker.engine import Engine
    from broker.events import EventBus


async def registered_robot(session: AsyncSession, robot_id: str) -> RobotRow:
    """The robot's row; `NotFound` (404) if it was never registered."""
    row = await session.get(RobotRow, robot_id)
    if row is None:
        raise NotFound("robot", robot_id)
    return row


async def heartbeat(
    engine: Engine,
    readers: async_sessionmaker[AsyncSession],
    principal: Principal,
    robot_id: str,
) -> tuple[float, Ride | None]:
    """Renew the robot's lease: when it now expires (Unix time) and the robot's live ride.
    A robot beats for itself (no session, no database round trip: its token names a
    registered robot), an admin for any registered robot (a session of `readers` reads it, and
    is closed before the engine runs). The engine notes the time for the robot's
    ``last_heartbeat_at`` (`Engine.heartbeats`)."""
    authorize_robot(principal, robot_id=robot_id, operator_role="admin")
    if principal.kind != "robot":
        async with readers() as session:
            await registered_robot(session, robot_id)
    lease = await engine.heartbeat(robot_id=robot_id)
    _, active = engine.robot(robot_id)
    return lease, active


async def raise_alert(
    bus: EventBus, session: AsyncSession, principal: Principal, robot_id: str, body: AlertIn
) -> AlertOut:
    """A robot's alert for the operators (a wait past its bound, a stranded ride): kept in the
    audit log and published on the event stream (``event: alert``, operators only)."""
    authorize_robot(principal, robot_id=robot_id, operator_role="admin")
    await registered_robot(session, robot_id)
    alert = AlertOut(robot_id=robot_id, message=body.message, ride_id=body.ride_id, at=utcnow())
    detail = {"message": body.message, "ride_id": body.ride_id}
    actor = f"{principal.kind}:{principal.subject}"
    await record(
        session, actor=actor, action="robot.alert", target=f"robot:{robot_id}", detail=detail
    )
    await session.commit()
    await session.close()
    bus.publish("alert", alert)
    return alert
