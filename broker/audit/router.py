"""/api/v1/audit: the audit log, newest first (operators only, viewer or higher)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Query
from pydantic import AwareDatetime
from sqlalchemy.ext.asyncio import AsyncSession

from broker.api_types import MaxOffset
from broker.audit.schemas import Action, Actor, AuditOut, Target
from broker.audit.service import entries
from broker.auth.dependencies import get_reader, require_operator
from broker.auth.service import Principal
from broker.errors import ERROR_RESPONSES

router = APIRouter(prefix="/audit", tags=["audit"], responses=ERROR_RESPONSES)


@router.get("", response_model=list[AuditOut])
async def list_audit(
    session: Annotated[AsyncSession, Depends(get_reader)],
    _: Annotated[Principal, Depends(require_operator("viewer"))],
    actor: Annotated[Actor | None, Query()] = None,
    action: Annotated[Action | None, Query()] = None,
    target: Annotated[Target | None, Query()] = None,
    since: Annotated[AwareDatetime | None, Query(description="at or after")] = None,
    until: Annotated[AwareDatetime | None, Query(description="before")] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MaxOffset)] = 0,
) -> list[AuditOut]:
    rows = await entries(
        session,
        actor=actor,
        action=action,
        target=target,
        since=since,
        until=until,
        limit=limit,
        offset=offset,
    )
    return [AuditOut.model_validate(row, from_attributes=True) for row in rows]
