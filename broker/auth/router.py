"""/api/v1/me: who the caller's token is (a client shows or hides what its role allows)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends
from pydantic import BaseModel, Field

from broker.auth.dependencies import get_principal
from broker.auth.service import Principal, Role
from broker.errors import ERROR_RESPONSES

router = APIRouter(tags=["auth"], responses=ERROR_RESPONSES)


class MeOut(BaseModel):
    kind: str = Field(description="robot or operator")
    subject: str = Field(description="the robot id, or the operator's name")
    role: Role = Field(description="robot, viewer, operator or admin")


@router.get("/me", response_model=MeOut)
async def me(principal: Annotated[Principal, Depends(get_principal)]) -> MeOut:
    return MeOut(kind=principal.kind, subject=principal.subject, role=principal.role)
