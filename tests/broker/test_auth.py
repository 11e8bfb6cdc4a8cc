"""Tokens: created once, stored hashed, authenticate until revoked; roles and dependencies."""

from __future__ import annotations

import asyncio
from datetime import timedelta
from typing import Annotated

import httpx
import pytest
from fastapi import Depends, FastAPI, Request
from fastapi.responses import JSONResponse
from sqlalchemy import select
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.auth.dependencies import (
    get_principal,
    get_session,
    require_operator,
    require_robot_or_operator,
)
from broker.auth.exceptions import AuthError, Forbidden, InvalidToken
from broker.auth.models import CredentialRow
from broker.auth.service import (
    Principal,
    authenticate,
    authorize_robot,
    create_credential,
    create_robot_credential,
    hash_token,
    new_token,
    revoke,
)
from broker.robots.models import RobotRow


def test_tokens_are_random_and_hashes_are_sha256_hex() -> None:
    tokens = {new_token() for _ in range(100)}
    assert len(tokens) == 100
    token = tokens.pop()
    assert token.startswith("feb_") and len(token) >= 40
    digest = hash_token(token)
    assert len(digest) == 64 and int(digest, 16) >= 0
    assert digest == hash_token(token) != hash_token(token + "x")


async def test_created_token_authenticates(session: AsyncSession) -> None:
    row, token = await create_credential(session, kind="operator", subject="alice", role="operator")
    await session.commit()

    principal = await authenticate(session, token=token)
    assert principal == Principal(
        kind="operator", subject="alice", role="operator", credential_id=row.id
    )
    assert not principal.is_robot
    stored = await session.scalar(select(CredentialRow).where(CredentialRow.id == row.id))
    assert stored is not None
    assert stored.token_hash == hash_token(token) != token
    assert token not in (stored.token_hash, stored.token_prefix)
    assert token.startswith(stored.token_prefix) and len(stored.token_prefix) == 12


async def test_wrong_tokens_are_invalid(session: AsyncSession) -> None:
    _, token = await create_credential(session, kind="operator", subject="a", role="viewer")
    for wrong in ("", token[:-1], token + "x", new_token(), hash_token(token), "x" * 10_000):
        with pytest.raises(InvalidToken):
            await authenticate(session, token=wrong)


async def test_revoked_token_is_invalid(session: AsyncSession) -> None:
    row, token = await create_credential(session, kind="operator", subject="a", role="admin")
    await session.commit()
    revoked = await revoke(session, credential_id=row.id)
    await session.commit()
    assert revoked is not None and revoked.revoked_at is not None
    with pytest.raises(InvalidToken, match="revoked"):
        await authenticate(session, token=token)
    again = await revoke(session, credential_id=row.id)
    assert again is not None and again.revoked_at == revoked.revoked_at
    assert await revoke(session, credential_id=row.id + 1000) is None


async def test_last_used_is_refreshed_at_most_once_a_minute(session: AsyncSession) -> None:
    row, token = await create_credential(session, kind="operator", subject="a", role="viewer")
    assert row.last_used_at is None
    await authenticate(session, token=token)
    first = row.last_used_at
    assert first is not None
    await authenticate(session, token=token)
    assert row.last_used_at == first
    row.last_used_at = first - timedelta(minutes=2)
    await authenticate(session, token=token)
    assert row.last_used_at is not None and row.last_used_at > first


async def test_robot_credential_registers_the_robot(session: AsyncSession) -> None:
    row, token = await create_robot_credential(session, robot_id="amr-7")
    await session.commit()
    robot = await session.get(RobotRow, "amr-7")
    assert robot is not None and (robot.name, robot.footprint_m2) == ("amr-7", 0.5)
    principal = await authenticate(session, token=token)
    assert principal.is_robot and principal.subject == "amr-7" and principal.role == "robot"
    # a second token for the same robot keeps the robot as it is
    await create_robot_credential(session, robot_id="amr-7", footprint_m2=0.9)
    assert (await session.get(RobotRow, "amr-7")).footprint_m2 == 0.5  # type: ignore[union-attr]
    assert row.kind == "robot"


@pytest.mark.parametrize(
    ("kind", "role"),
    [("robot", "admin"), ("operator", "robot"), ("operator", "root"), ("human", "viewer")],
)
async def test_kind_and_role_must_match(session: AsyncSession, kind: str, role: str) -> None:
    with pytest.raises(ValueError):
        await create_credential(session, kind=kind, subject="x", role=role)  # type: ignore[arg-type]


def _principal(role: str, kind: str = "operator") -> Principal:
    return Principal(kind=kind, subject="s", role=role, credential_id=1)  # type: ignore[arg-type]


def test_role_ordering() -> None:
    viewer, operator, admin = _principal("viewer"), _principal("operator"), _principal("admin")
    robot = _principal("robot", "robot")
    assert [viewer.allows(r) for r in ("viewer", "operator", "admin")] == [True, False, False]
    assert [operator.allows(r) for r in ("viewer", "operator", "admin")] == [True, True, False]
    assert [admin.allows(r) for r in ("viewer", "operator", "admin")] == [True, True, True]
    assert [robot.allows(r) for r in ("viewer", "operator", "admin")] == [False, False, False]
    assert robot.is_robot and not admin.is_robot
    with pytest.raises(ValueError):
        admin.allows("robot")  # type: ignore[arg-type]


def test_authorize_robot() -> None:
    robot = Principal(kind="robot", subject="r1", role="robot", credential_id=1)
    authorize_robot(robot, robot_id="r1", operator_role="operator")
    with pytest.raises(Forbidden):
        authorize_robot(robot, robot_id="r2", operator_role="operator")
    authorize_robot(_principal("operator"), robot_id="r2", operator_role="operator")
    with pytest.raises(Forbidden):
        authorize_robot(_principal("viewer"), robot_id="r2", operator_role="operator")


def test_error_tree() -> None:
    assert issubclass(InvalidToken, AuthError) and issubclass(Forbidden, AuthError)
    assert (InvalidToken.status_code, Forbidden.status_code) == (401, 403)


# --- the FastAPI dependencies, through a small app ---------------------------------------------


def _app(session_factory: async_sessionmaker[AsyncSession]) -> FastAPI:
    from broker.auth.authenticator import Authenticator

    app = FastAPI()
    app.state.sessionmaker = session_factory
    app.state.authenticator = Authenticator(session_factory)

    @app.exception_handler(AuthError)
    async def _auth_error(_request: Request, exc: AuthError) -> JSONResponse:
        return JSONResponse({"detail": exc.message}, status_code=exc.status_code)

    @app.get("/me")
    async def me(principal: Annotated[Principal, Depends(get_principal)]) -> dict[str, str]:
        return {"subject": principal.subject, "role": principal.role}

    @app.get("/ops")
    async def ops(
        principal: Annotated[Principal, Depends(require_operator("operator"))],
    ) -> dict[str, str]:
        return {"subject": principal.subject}

    @app.get("/rides")
    async def rides(
        principal: Annotated[Principal, Depends(require_robot_or_operator("viewer"))],
        session: Annotated[AsyncSession, Depends(get_session)],
    ) -> dict[str, int]:
        robots = (await session.scalars(select(RobotRow))).all()
        return {"robots": len(robots)}

    return app


async def test_dependencies(
    session: AsyncSession, session_factory: async_sessionmaker[AsyncSession]
) -> None:
    _, viewer = await create_credential(session, kind="operator", subject="v", role="viewer")
    _, operator = await create_credential(session, kind="operator", subject="o", role="operator")
    _, robot = await create_robot_credential(session, robot_id="r1")
    await session.commit()

    transport = httpx.ASGITransport(app=_app(session_factory))
    async with httpx.AsyncClient(transport=transport, base_url="http://broker") as client:

        async def status(path: str, authorization: str | None) -> int:
            headers = {"Authorization": authorization} if authorization else {}
            return (await client.get(path, headers=headers)).status_code

        assert await status("/me", None) == 401
        assert await status("/me", viewer) == 401  # no scheme
        assert await status("/me", f"Basic {viewer}") == 401
        assert await status("/me", "Bearer ") == 401
        assert await status("/me", "Bearer nope") == 401
        response = await client.get("/me", headers={"Authorization": f"bearer {viewer}"})
        assert response.json() == {"subject": "v", "role": "viewer"}

        assert await status("/ops", f"Bearer {viewer}") == 403
        assert await status("/ops", f"Bearer {robot}") == 403
        assert await status("/ops", f"Bearer {operator}") == 200

        for token in (viewer, operator, robot):
            response = await client.get("/rides", headers={"Authorization": f"Bearer {token}"})
            assert response.json() == {"robots": 1}


class _Counting:
    """A session factory that counts the sessions it opens (each lookup or sweep opens one)."""

    def __init__(self, factory: async_sessionmaker[AsyncSession]) -> None:
        self.factory, self.opened = factory, 0

    def __call__(self) -> AsyncSession:
        self.opened += 1
        return self.factory()


async def test_requests_that_miss_the_cache_together_share_one_lookup(
    session: AsyncSession, session_factory: async_sessionmaker[AsyncSession]
) -> None:
    from broker.auth.authenticator import Authenticator

    _, token = await create_credential(session, kind="operator", subject="v", role="viewer")
    await session.commit()
    counting = _Counting(session_factory)

    authenticator = Authenticator(counting)  # type: ignore[arg-type]
    principals = await asyncio.gather(*(authenticator.principal(token) for _ in range(50)))
    assert {p.subject for p in principals} == {"v"} and counting.opened == 1
    with pytest.raises(InvalidToken):
        await asyncio.gather(*(authenticator.principal("feb_unknown") for _ in range(5)))
    assert counting.opened == 2


async def test_a_revoked_token_is_refused_after_the_next_sweep_with_one_query_for_all(
    session: AsyncSession, session_factory: async_sessionmaker[AsyncSession]
) -> None:
    from broker.auth.authenticator import Authenticator

    tokens = []
    for n in range(20):
        row, token = await create_credential(
            session, kind="operator", subject=f"v{n}", role="viewer"
        )
        tokens.append((row.id, token))
    await session.commit()
    counting = _Counting(session_factory)

    authenticator = Authenticator(counting, revoked_within_s=60.0)  # type: ignore[arg-type]
    for _, token in tokens:
        await authenticator.principal(token)
    assert counting.opened == 20
    await revoke(session, credential_id=tokens[3][0])
    await session.commit()
    # still trusted from its lookup: the cache answers, and does not know of the revocation
    assert (await authenticator.principal(tokens[3][1])).subject == "v3"
    await authenticator.sweep()
    assert counting.opened == 21  # one query for every cached token
    with pytest.raises(InvalidToken, match="revoked"):
        await authenticator.principal(tokens[3][1])
    for _, token in tokens[4:]:
        await authenticator.principal(token)
    assert counting.opened == 22  # the revoked one looked up again; the others from the cache


async def test_a_cached_token_is_looked_up_again_when_no_sweep_ran_within_the_bound(
    session: AsyncSession, session_factory: async_sessionmaker[AsyncSession]
) -> None:
    from broker.auth.authenticator import Authenticator

    row, token = await create_credential(session, kind="operator", subject="v", role="viewer")
    await session.commit()
    authenticator = Authenticator(session_factory, revoked_within_s=0.2)
    await authenticator.principal(token)
    await revoke(session, credential_id=row.id)
    await session.commit()
    await asyncio.sleep(0.3)  # no sweep (the database could be unreachable): trust runs out
    with pytest.raises(InvalidToken, match="revoked"):
        await authenticator.principal(token)


async def test_stamps_are_written_in_one_batch_at_their_resolution(
    session: AsyncSession, session_factory: async_sessionmaker[AsyncSession]
) -> None:
    from datetime import UTC, datetime, timedelta

    from sqlalchemy import Table

    from broker.bookkeeping import Stamps

    for n in range(3):
        await create_robot_credential(session, robot_id=f"r{n}")
    await session.commit()
    table: Table = RobotRow.__table__  # type: ignore[assignment]
    stamps = Stamps(table, "last_heartbeat_at", session_factory, resolution=timedelta(seconds=30))
    t0 = datetime(2026, 12, 15, 12, 0, tzinfo=UTC)
    assert stamps.note("r0", t0) and stamps.note("r1", t0)
    assert not stamps.note("r0", t0 + timedelta(seconds=10))  # within the resolution
    await stamps.flush()
    assert stamps.note("r0", t0 + timedelta(seconds=31))
    await stamps.flush()
    await stamps.flush()  # nothing noted: nothing written

    async with session_factory() as check:
        beats = dict((await check.execute(select(RobotRow.id, RobotRow.last_heartbeat_at))).all())
    assert beats == {"r0": t0 + timedelta(seconds=31), "r1": t0, "r2": None}


async def test_requests_with_untrusted_cached_tokens_share_one_sweep(
    session: AsyncSession, session_factory: async_sessionmaker[AsyncSession]
) -> None:
    from broker.auth.authenticator import Authenticator

    tokens = []
    for n in range(30):
        _, token = await create_credential(session, kind="operator", subject=f"v{n}", role="viewer")
        tokens.append(token)
    await session.commit()
    counting = _Counting(session_factory)

    authenticator = Authenticator(counting, revoked_within_s=0.2)  # type: ignore[arg-type]
    for token in tokens:
        await authenticator.principal(token)
    assert counting.opened == 30
    await asyncio.sleep(0.3)  # the sweeps fell behind: no cached token is trusted now
    principals = await asyncio.gather(*(authenticator.principal(t) for t in tokens))
    assert [p.subject for p in principals] == [f"v{n}" for n in range(30)]
    assert counting.opened == 31  # one sweep for all thirty, no lookup
