"""Request and response bodies of the robots API."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, ConfigDict, Field

from broker.api_types import ID_PATTERN, DisplayName, Reason, RobotId, StrictFloat
from broker.rides.schemas import RideOut


class RobotCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    id: RobotId
    name: DisplayName | None = None
    footprint_m2: StrictFloat = Field(default=0.5, gt=0, le=10, description="floor area in a car")


class RobotOut(BaseModel):
    id: str
    name: str
    footprint_m2: float
    registered_at: datetime
    last_heartbeat_at: datetime | None
    lease_expires_at: datetime | None = None
    active_ride: RideOut | None = None


class RobotCreated(BaseModel):
    robot: RobotOut
    token: str = Field(description="the robot's bearer token, shown this once")


class HeartbeatOut(BaseModel):
    robot_id: str
    lease_expires_at: datetime
    active_ride: RideOut | None


class AlertIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    message: Reason = Field(min_length=1, description="what the robot cannot solve alone")
    ride_id: str | None = Field(
        default=None, pattern=ID_PATTERN, description="the ride it is about, if any"
    )


class AlertOut(BaseModel):
    robot_id: str
    message: str
    ride_id: str | None
    at: datetime
