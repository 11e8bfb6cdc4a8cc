"""/api/v1/stats: figures over the stored rides (operators only: they show every robot)."""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Annotated

from fastapi import APIRouter, Depends, Query
from pydantic import BaseModel, Field
from sqlalchemy.ext.asyncio import AsyncSession

from broker.auth.dependencies import get_reader, require_operator
from broker.auth.service import Principal
from broker.db import utcnow
from broker.errors import ERROR_RESPONSES
from broker.rides.service import waits

router = APIRouter(prefix="/stats", tags=["stats"], responses=ERROR_RESPONSES)


class WaitOut(BaseModel):
    ride_id: str
    robot_id: str
    elevator_id: str
    requested_at: datetime = Field(description="when the ride was requested")
    boarded_at: datetime = Field(description="when its robot was told to enter (last board)")
    wait_s: float


@router.get("/waits", response_model=list[WaitOut])
async def list_waits(
    session: Annotated[AsyncSession, Depends(get_reader)],
    _: Annotated[Principal, Depends(require_operator("viewer"))],
    window_s: Annotated[int, Query(ge=60, le=7 * 24 * 3600)] = 3600,
) -> list[WaitOut]:
    found = await waits(session, since=utcnow() - timedelta(seconds=window_s))
    return [
        WaitOut(
            ride_id=w.ride_id,
            robot_id=w.robot_id,
            elevator_id=w.elevator_id,
            requested_at=w.requested_at,
            boarded_at=w.boarded_at,
            wait_s=round(w.wait_s, 3),
        )
        for w in found
    ]
