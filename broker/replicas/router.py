"""``GET /api/v1/replica``: which replica answers, whether it is the arbiter, who is."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Request
from pydantic import BaseModel, Field

from broker.auth.dependencies import require_operator
from broker.auth.service import Principal
from broker.errors import ERROR_RESPONSES

router = APIRouter(tags=["replicas"], responses=ERROR_RESPONSES)


class ArbiterOut(BaseModel):
    id: str
    url: str
    epoch: int


class ReplicaOut(BaseModel):
    id: str = Field(description="this replica (BROKER_REPLICA__ID)")
    role: str = Field(description="arbiter: it drives the cars; standby: it forwards")
    epoch: int | None = Field(description="the term this replica is the arbiter of")
    renewed_s_ago: float | None = Field(
        description="arbiter: seconds since its last lease renewal was sent"
    )
    arbiter: ArbiterOut | None = Field(description="the live lease's holder, as last read")
    last_error: str | None = Field(description="why the last lease call failed, if it did")


@router.get("/replica", response_model=ReplicaOut)
async def replica_status(
    request: Request, _: Annotated[Principal, Depends(require_operator("viewer"))]
) -> ReplicaOut:
    return ReplicaOut.model_validate(request.app.state.replica.status())
