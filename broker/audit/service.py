"""Writing the audit log. Reading it is a plain query on `AuditRow`, newest first."""

from __future__ import annotations

from typing import Any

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
