"""The audit log's API view."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from pydantic import BaseModel, Field

from broker.api_types import Printable

Actor = Annotated[str, Field(min_length=1, max_length=200), Printable]
Action = Annotated[str, Field(min_length=1, max_length=64), Printable]
Target = Annotated[str, Field(min_length=1, max_length=200), Printable]


class AuditOut(BaseModel):
    id: int
    at: datetime
    actor: str = Field(description="who: operator:NAME, robot:ID")
    action: str = Field(description="what: elevator.mode, ride.cancel, robot.alert, ...")
    target: str = Field(description="on what: an elevator, ride or robot id")
    detail: dict[str, Any]
