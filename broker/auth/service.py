"""Bearer tokens for robots and operators: creation, authentication, revocation.

A token is ``feb_`` followed by 43 url-safe characters (32 random bytes). Only its SHA-256 is
stored, plus its first 12 characters so an operator can tell tokens apart in ``token list``.
The plaintext is returned once, by `create_credential`, and never again.
"""

from __future__ import annotations

import hashlib
import re
import secrets
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Final, Literal, cast

from sqlalchemy import select
from sqlalchemy.ext.asyncio import AsyncSession

from broker.auth.exceptions import Forbidden, InvalidToken
from broker.auth.models import CredentialRow
from broker.db import utcnow
from broker.robots.models import ROBOT_ID_PATTERN, RobotRow

Kind = Literal["robot", "operator"]
Role = Literal["robot", "viewer", "operator", "admin"]
OperatorRole = Literal["viewer", "operator", "admin"]

TOKEN_PREFIX: Final = "feb_"
PREFIX_LENGTH: Final = 12
OPERATOR_ROLES: Final[tuple[OperatorRole, ...]] = ("viewer", "operator", "admin")
# last_used_at is bookkeeping for operators, not an audit trail: writing it on every request
# would turn every read into a write, so it is refreshed at most this often
LAST_USED_RESOLUTION: Final = timedelta(minutes=1)
_MAX_TOKEN_LENGTH: Final = 256


@dataclass(frozen=True, slots=True)
class Principal:
    """Who is calling: a robot (role ``robot``) or an operator (viewer < operator < admin)."""

    kind: Kind
    subject: str
    role: Role
    credential_id: int
    # a robot's registered footprint, read with its token (spares the ride request a lookup)
    footprint_m2: float | None = None

    @property
    def is_robot(self) -> bool:
        return self.kind == "robot"

    def allows(self, role_needed: OperatorRole) -> bool:
        """True if this is an operator whose role is at least `role_needed`. Never a robot."""
        if role_needed not in OPERATOR_ROLES:
            raise ValueError(f"{role_needed!r} is not an operator role")
        if self.role not in OPERATOR_ROLES:
            return False
        return OPERATOR_ROLES.index(self.role) >= OPERATOR_ROLES.index(role_needed)  # type: ignore[arg-type]


def new_token() -> str:
    """A fresh random bearer token (256 bits of entropy)."""
    return TOKEN_PREFIX + secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    """SHA-256 hex of the token.

    A fast unsalted hash is right here, unlike for passwords: the tokens are 256 random bits,
    so there is no dictionary to try and brute force is hopeless however fast the hash is,
    and a deterministic hash lets `authenticate` find the row by an indexed equality lookup.
    """
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def _check_kind_role(kind: str, role: str) -> None:
    if kind == "robot":
        if role != "robot":
            raise ValueError(f"a robot credential has role 'robot', not {role!r}")
    elif kind == "operator":
        if role not in OPERATOR_ROLES:
            raise ValueError(f"an operator role is one of {OPERATOR_ROLES}, not {role!r}")
    else:
        raise ValueError(f"kind is 'robot' or 'operator', not {kind!r}")


async def create_credential(
    session: AsyncSession, *, kind: Kind, subject: str, role: Role
) -> tuple[CredentialRow, str]:
    """Add a credential (flushed, not committed); returns it and the plaintext token, once."""
    _check_kind_role(kind, role)
    if not subject or len(subject) > 200:
        raise ValueError("subject must be 1 to 200 characters")
    token = new_token()
    row = CredentialRow(
        token_hash=hash_token(token),
        token_prefix=token[:PREFIX_LENGTH],
        kind=kind,
        subject=subject,
        role=role,
    )
    session.add(row)
    await session.flush()
    return row, token


async def create_robot_credential(
    session: AsyncSession, *, robot_id: str, name: str | None = None, footprint_m2: float = 0.5
) -> tuple[CredentialRow, str]:
    """A robot credential, registering the robot first if it is not known yet.

    Raises `ValueError` for an id the API would refuse (see `ROBOT_ID_PATTERN`)."""
    if not re.fullmatch(ROBOT_ID_PATTERN, robot_id):
        raise ValueError(f"robot id {robot_id!r} must be 1-64 letters, digits, '_', '.' or '-'")
    if await session.get(RobotRow, robot_id) is None:
        session.add(RobotRow(id=robot_id, name=name or robot_id, footprint_m2=footprint_m2))
        await session.flush()
    return await create_credential(session, kind="robot", subject=robot_id, role="robot")


def token_key(token: str) -> str:
    """The hash a presented token is looked up by; `InvalidToken` for one that cannot be."""
    if not token or len(token) > _MAX_TOKEN_LENGTH:
        raise InvalidToken("invalid token")
    return hash_token(token)


async def lookup(session: AsyncSession, *, token: str) -> tuple[Principal, datetime | None]:
    """The principal of a bearer token and when it was last used (read only); `InvalidToken`
    if it is unknown or revoked."""
    key = token_key(token)
    found = (await lookup_hashes(session, [key])).get(key, InvalidToken("invalid token"))
    if isinstance(found, InvalidToken):
        raise found
    return found


async def lookup_hashes(
    session: AsyncSession, hashes: Sequence[str]
) -> dict[str, tuple[Principal, datetime | None] | InvalidToken]:
    """`lookup` of many tokens by their hashes in one query: for each known hash, its
    principal and last use, or the `InvalidToken` of a revoked one (unknown hashes are
    absent)."""
    rows = await session.execute(
        select(CredentialRow, RobotRow.footprint_m2)
        .outerjoin(
            RobotRow, (CredentialRow.kind == "robot") & (RobotRow.id == CredentialRow.subject)
        )
        .where(CredentialRow.token_hash.in_(hashes))
    )
    found: dict[str, tuple[Principal, datetime | None] | InvalidToken] = {}
    for row, footprint in rows:
        if row.revoked_at is not None:
            found[row.token_hash] = InvalidToken("token revoked")
            continue
        found[row.token_hash] = (principal_of(row, footprint_m2=footprint), row.last_used_at)
    return found


def principal_of(row: CredentialRow, *, footprint_m2: float | None) -> Principal:
    """Who a credential is (`footprint_m2`: its robot's, None for an operator)."""
    # the table's CHECK constraints keep kind and role in range
    return Principal(
        kind=cast(Kind, row.kind),
        subject=row.subject,
        role=cast(Role, row.role),
        credential_id=row.id,
        footprint_m2=footprint_m2,
    )


async def authenticate(session: AsyncSession, *, token: str) -> Principal:
    """The principal of a bearer token; `InvalidToken` if it is unknown or revoked.

    Refreshes ``last_used_at`` (at most once a minute) in the session: the caller commits.
    The API authenticates through `broker.auth.authenticator.Authenticator` instead, which
    caches principals and batches these writes.
    """
    principal, last_used = await lookup(session, token=token)
    now = utcnow()
    if last_used is None or now - last_used >= LAST_USED_RESOLUTION:
        row = await session.get(CredentialRow, principal.credential_id)
        assert row is not None
        row.last_used_at = now
        await session.flush()
    return principal


async def revoke(session: AsyncSession, *, credential_id: int) -> CredentialRow | None:
    """Revoke a credential (flushed, not committed); None if there is no such credential.

    Revoking twice keeps the first revocation time.
    """
    row = await session.get(CredentialRow, credential_id)
    if row is None:
        return None
    if row.revoked_at is None:
        row.revoked_at = utcnow()
        await session.flush()
    return row


async def list_credentials(session: AsyncSession) -> list[CredentialRow]:
    """Every credential, oldest first (revoked ones included)."""
    return list(await session.scalars(select(CredentialRow).order_by(CredentialRow.id)))


def authorize_robot(principal: Principal, *, robot_id: str, operator_role: OperatorRole) -> None:
    """A robot may act only as itself; an operator needs `operator_role`. Else `Forbidden`."""
    if principal.is_robot:
        if principal.subject != robot_id:
            raise Forbidden(f"robot {principal.subject!r} cannot act for robot {robot_id!r}")
    elif not principal.allows(operator_role):
        raise Forbidden(f"role {operator_role!r} or higher needed")


def admit_robot_or_operator(principal: Principal, role: OperatorRole) -> None:
    """Any robot, and operators with at least `role`; `Forbidden` otherwise. Whether a robot
    may touch a given ride or robot is `authorize_robot`'s check, later."""
    if not (principal.is_robot or principal.allows(role)):
        raise Forbidden(f"a robot or role {role!r} or higher needed")
