"""FastAPI dependencies: the request's database session and the authenticated principal.

The app's lifespan sets ``app.state.sessionmaker`` (an ``async_sessionmaker[AsyncSession]``).
Usage in a router::

    @router.post("/elevators/{elevator_id}/mode")
    async def set_mode(
        ...,
        session: Annotated[AsyncSession, Depends(get_session)],
        principal: Annotated[Principal, Depends(require_operator("operator"))],
    ): ...
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.auth.exceptions import Forbidden, InvalidToken
from broker.auth.service import OperatorRole, Principal, authenticate


def _sessionmaker(request: Request) -> async_sessionmaker[AsyncSession]:
    maker: async_sessionmaker[AsyncSession] | None = getattr(
        request.app.state, "sessionmaker", None
    )
    if maker is None:
        raise RuntimeError("app.state.sessionmaker is not set: the lifespan did not run")
    return maker


async def get_session(request: Request) -> AsyncIterator[AsyncSession]:
    """One session per request. It does not commit: services commit what they change.

    Whatever is left uncommitted when the request ends is rolled back by closing the session.
    """
    async with _sessionmaker(request)() as session:
        yield session


async def get_principal(request: Request) -> Principal:
    """The caller named by ``Authorization: Bearer <token>``; `InvalidToken` otherwise.

    Uses a short session of its own, committed at once, so that the ``last_used_at`` refresh
    neither depends on nor mixes with the request's own transaction.
    """
    header = request.headers.get("authorization")
    if header is None:
        raise InvalidToken("missing Authorization header")
    scheme, _, token = header.partition(" ")
    token = token.strip()
    if scheme.lower() != "bearer" or not token or " " in token:
        raise InvalidToken("Authorization header must be 'Bearer <token>'")
    async with _sessionmaker(request)() as session:
        principal = await authenticate(session, token=token)
        await session.commit()
    return principal


def require_operator(role: OperatorRole) -> Callable[..., Awaitable[Principal]]:
    """A dependency that admits operators with at least `role` (robots are `Forbidden`)."""

    async def dependency(principal: Annotated[Principal, Depends(get_principal)]) -> Principal:
        if not principal.allows(role):
            raise Forbidden(f"role {role!r} or higher needed")
        return principal

    return dependency


def require_robot_or_operator(role: OperatorRole) -> Callable[..., Awaitable[Principal]]:
    """A dependency that admits any robot, and operators with at least `role`.

    Whether a robot may touch a given ride or robot id is the route's check
    (`broker.auth.service.authorize_robot`).
    """

    async def dependency(principal: Annotated[Principal, Depends(get_principal)]) -> Principal:
        if not (principal.is_robot or principal.allows(role)):
            raise Forbidden(f"a robot or role {role!r} or higher needed")
        return principal

    return dependency
