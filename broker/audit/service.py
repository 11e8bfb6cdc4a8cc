"""Writing the audit log (`record`) and reading it (`entries`, newest first)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.ext.asyncio import AsyncSession

from broker.audit.models import AuditRow


async def record(
    session: AsyncSession,
    *,
    actor: str,
    action: str,
    target: str,
    detail: dict[str, Any] | None = None,
) -> AuditRow:
    """Add one audit entry to the session's transaction (flushed, not committed).

    It commits with the change it describes, or not at all: the caller owns the transaction.
    """
    row = AuditRow(actor=actor, action=action, target=target, detail=dict(detail or {}))
    session.add(row)
    await session.flush()
    return row


async def entries(
    session: AsyncSession,
    *,
    actor: str | None = None,
    action: str | None = None,
    target: str | None = None,
    since: datetime | None = None,
    until: datetime | None = None,
    limit: int = 100,
    offset: int = 0,
) -> list[AuditRow]:
    """Audit entries, newest first (then by id, newest first); each filter an exact match,
    `since` inclusive, `until` exclusive."""
    query = select(AuditRow).order_by(AuditRow.at.desc(), AuditRow.id.desc())
    for column, value in (
        (AuditRow.actor, actor),
        (AuditRow.action, action),
        (AuditRow.target, target),
    ):
        if value is not None:
            query = query.where(column == value)
    if since is not None:
        query = query.where(AuditRow.at >= since)
    if until is not None:
        query = query.where(AuditRow.at < until)
    return list(await session.scalars(query.limit(limit).offset(offset)))
