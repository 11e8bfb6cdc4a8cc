"""What a caller may do with rides, whichever transport asked (REST: `broker.rides.router`;
zenoh: `broker.robot_api`): who may act on which ride is checked here, once, then the
engine's use case runs.

Order of checks, as docs/api.md says: an unknown ride is `NotFound` for every caller; then
who may act (another robot's ride, a viewer's cancel, an operator's report: `Forbidden`); then
the engine (a ride that has ended: `IllegalTransition`).
"""

from __future__ import annotations

from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.audit.service import record
from broker.auth.exceptions import Forbidden
from broker.auth.service import Principal, authorize_robot
from broker.core.ride import Ride
from broker.engine import Engine
from broker.errors import InvalidInput, NotFound
from broker.rides.schemas import CancelIn, ObservationIn, ProgressIn, RideCreate
from broker.robots.service import registered_robot

__all__ = ["cancel", "observe", "progress", "read", "request"]


async def request(
    engine: Engine,
    readers: async_sessionmaker[AsyncSession],
    principal: Principal,
    body: RideCreate,
) -> tuple[Ride, bool]:
    """The ride of this request and whether it was created now. A robot asks for itself; an
    operator names a registered robot (read with `readers`, closed before the engine runs)."""
    robot_id = body.robot_id or (principal.subject if principal.is_robot else None)
    if robot_id is None:
        raise InvalidInput("robot_id", "required when an operator asks for a ride")
    authorize_robot(principal, robot_id=robot_id, operator_role="operator")
    footprint = principal.footprint_m2 if principal.subject == robot_id else None
    if footprint is None:  # an operator asking for a robot: it must be registered
        async with readers() as session:
            footprint = (await registered_robot(session, robot_id)).footprint_m2
    return await engine.request_ride(
        robot_id=robot_id,
        client_request_id=body.client_request_id,
        origin=body.origin,
        destination=body.destination,
        footprint_m2=body.footprint_m2 or footprint,
        priority=body.priority,
        at_hall=body.at_hall,
    )


async def read(engine: Engine, principal: Principal, ride_id: str) -> Ride:
    """The ride, live or ended, if this caller may see it (`NotFound` for everybody otherwise)."""
    ride = await engine.ride(ride_id)
    if ride is None:
        raise NotFound("ride", ride_id)
    authorize_robot(principal, robot_id=ride.robot_id, operator_role="viewer")
    return ride


async def cancel(
    engine: Engine,
    writer: async_sessionmaker[AsyncSession],
    principal: Principal,
    ride_id: str,
    body: CancelIn,
) -> Ride:
    """Cancel the ride; an operator's cancel is written to the audit log too (with `writer`,
    once the engine has cancelled: the ride's history has it in any case)."""
    await read(engine, principal, ride_id)
    if not principal.is_robot and not principal.allows("operator"):
        raise Forbidden("role 'operator' or higher needed")
    actor = f"{principal.kind}:{principal.subject}"
    ride = await engine.cancel(ride_id=ride_id, actor=actor, reason=body.reason)
    if not principal.is_robot:
        async with writer() as session:
            detail = {"reason": body.reason, "robot_id": ride.robot_id}
            await record(session, actor=actor, action="ride.cancel", target=ride_id, detail=detail)
            await session.commit()
    return ride


async def progress(engine: Engine, principal: Principal, ride_id: str, body: ProgressIn) -> Ride:
    await _robot_only(engine, principal, ride_id)
    return await engine.progress(
        ride_id=ride_id, robot_id=principal.subject, progress=body.progress
    )


async def observe(engine: Engine, principal: Principal, ride_id: str, body: ObservationIn) -> Ride:
    await _robot_only(engine, principal, ride_id)
    return await engine.observe(
        ride_id=ride_id,
        robot_id=principal.subject,
        observation=body.observation,
        value=body.value,
    )


async def _robot_only(engine: Engine, principal: Principal, ride_id: str) -> None:
    ride = await read(engine, principal, ride_id)
    if not principal.is_robot:
        raise Forbidden("only the ride's robot reports its progress and observations")
    authorize_robot(principal, robot_id=ride.robot_id, operator_role="admin")
