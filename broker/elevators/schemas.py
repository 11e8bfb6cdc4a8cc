"""Request and response bodies of the elevators API."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, ConfigDict, Field

from broker.api_types import Reason
from broker.core.car import Mode
from broker.rides.schemas import RideOut
from broker.snapshots import CarSnapshot


class ModeIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    mode: Mode
    reason: Reason = ""


class FloorEstimateOut(BaseModel):
    value: str | None
    confidence: float
    source: str


class CapacityOut(BaseModel):
    robots: int | None
    area_m2: float | None


class StopOut(BaseModel):
    floor: str
    pickups: list[str]
    dropoffs: list[str]


class HoldOut(BaseModel):
    ride_id: str
    expires_at: datetime = Field(
        description="when the hold ends unless the robot's heartbeat renews it (never past "
        "the stop's cap)"
    )


class ElevatorOut(BaseModel):
    id: str
    floors: list[str]
    mode: Mode
    mode_reason: str | None
    adapter: str = Field(description="tcp, mqtt or none")
    health: str = Field(description="adapter health: connecting, connected, degraded, ...")
    assignable: bool = Field(description="new rides may be given to this car now")
    phase: str = Field(description="idle, travelling (to the next stop) or at_stop")
    door: str
    door_held: bool = Field(description="the broker holds the door-open button")
    pressed_floors: list[str] = Field(
        description="floor buttons the broker pressed that the car has not served yet"
    )
    motion: str = Field(
        description="stopped (door seen open), travelling (door closed, bound for a pressed "
        "floor) or unknown"
    )
    holders: list[str] = Field(description="rides holding the door now")
    holds: list[HoldOut] = Field(description="each holder's hold and when it ends")
    floor: FloorEstimateOut
    capacity: CapacityOut
    riders: list[str]
    plan: list[StopOut]

    @classmethod
    def of(cls, snapshot: CarSnapshot) -> ElevatorOut:
        return cls.model_validate(snapshot, from_attributes=True)


class QueueOut(BaseModel):
    elevator_id: str
    plan: list[StopOut] = Field(description="the car's stops in order, with who boards and leaves")
    rides: list[RideOut] = Field(description="the rides of the plan, in plan order")
    waiting: list[RideOut] = Field(
        description="rides without a car yet that this car could serve, in the order considered"
    )
