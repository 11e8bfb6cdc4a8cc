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

import re
from collections.abc import AsyncIterator, Callable
from functools import partial

from fastapi import Request
from fastapi.openapi.models import HTTPBearer as HTTPBearerModel
from fastapi.security.base import SecurityBase
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.auth.authenticator import Authenticator
from broker.auth.exceptions import Forbidden, InvalidToken
from broker.auth.service import OperatorRole, Principal, admit_robot_or_operator


def _sessionmaker(request: Request) -> async_sessionmaker[AsyncSession]:
    maker: async_sessionmaker[AsyncSession] | None = getattr(
        request.app.state, "sessionmaker", None
    )
    if maker is None:
        raise RuntimeError("app.state.sessionmaker is not set: the lifespan did not run")
    return maker


async def get_readers(request: Request) -> async_sessionmaker[AsyncSession]:
    """The sessions on the read-only connections (SQLite: beside the writer, so that a lookup
    never queues behind the writes; PostgreSQL: the same pool), for a route that reads only
    sometimes: an unused dependency costs nothing."""
    maker: async_sessionmaker[AsyncSession] | None = getattr(request.app.state, "readers", None)
    return maker or _sessionmaker(request)


async def get_reader(request: Request) -> AsyncIterator[AsyncSession]:
    """One session per request on the read-only connections (`get_readers`). For routes that
    only read."""
    async with (await get_readers(request))() as session:
        yield session


async def get_writer(request: Request) -> async_sessionmaker[AsyncSession]:
    """The sessions that write, for a route that writes only after the engine has acted (a
    session held while the engine works would hold a pooled connection)."""
    return _sessionmaker(request)


async def get_authenticator(request: Request) -> Authenticator:
    """Who the tokens are (`Authenticator`), set by the lifespan."""
    authenticator: Authenticator | None = getattr(request.app.state, "authenticator", None)
    if authenticator is None:
        raise RuntimeError("app.state.authenticator is not set: the lifespan did not run")
    return authenticator


async def get_session(request: Request) -> AsyncIterator[AsyncSession]:
    """One session per request. It does not commit: services commit what they change.

    Whatever is left uncommitted when the request ends is rolled back by closing the session.
    """
    async with _sessionmaker(request)() as session:
        yield session


_HEADER = re.compile(r"(?i:bearer) ([!-~]+)")  # the scheme, one space, the token (no spaces)


class Caller(SecurityBase):
    """A dependency: the principal named by ``Authorization: Bearer <token>``, admitted by
    `admit` (which raises `Forbidden`); `InvalidToken` without a valid token.

    The header must be exactly the scheme (``Bearer``, any case, as RFC 7235 says), one space
    and the token: anything else is refused, never guessed at. The principal comes from the
    app's `Authenticator` (cached, last use noted without a write per request).

    It is the OpenAPI document's ``HTTPBearer`` security scheme too, so that a route's caller
    is one node of its dependencies: FastAPI solves every node on every request, and the scheme,
    the token and the role as three nodes cost a ride request about 35 µs of its CPU.
    """

    def __init__(self, admit: Callable[[Principal], None] | None = None) -> None:
        self.model = HTTPBearerModel(description="a robot's or an operator's token")
        self.scheme_name = "HTTPBearer"
        self._admit = admit

    async def __call__(self, request: Request) -> Principal:
        header = request.headers.get("authorization")
        if header is None:
            raise InvalidToken("missing Authorization header")
        match = _HEADER.fullmatch(header)
        if match is None:
            raise InvalidToken("Authorization header must be 'Bearer <token>'")
        principal = await (await get_authenticator(request)).principal(match.group(1))
        if self._admit is not None:
            self._admit(principal)
        return principal


get_principal = Caller()  # any caller with a valid token


def require_operator(role: OperatorRole) -> Caller:
    """A dependency that admits operators with at least `role` (robots are `Forbidden`)."""

    def admit(principal: Principal) -> None:
        if not principal.allows(role):
            raise Forbidden(f"role {role!r} or higher needed")

    return Caller(admit)


def require_robot_or_operator(role: OperatorRole) -> Caller:
    """A dependency that admits any robot, and operators with at least `role`.

    Whether a robot may touch a given ride or robot id is the route's check
    (`broker.auth.service.authorize_robot`).
    """
    return Caller(partial(admit_robot_or_operator, role=role))
