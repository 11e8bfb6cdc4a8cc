"""Request and response bodies of the rides API."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictInt

from broker.api_types import ClientRequestId, Floor, Reason, RobotId, StrictFloat
from broker.core.inputs import Observation, Progress
from broker.core.ride import Instruction, Ride, RideState, instruction
from broker.rides.service import to_datetime


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid")


class RideCreate(_In):
    client_request_id: ClientRequestId = Field(
        description="chosen by the client; sending the same id again returns the same ride",
    )
    origin: Floor
    destination: Floor
    robot_id: RobotId | None = Field(
        default=None,
        description="the robot to ride; a robot may leave it out (or name itself), "
        "an operator must give it",
    )
    priority: StrictInt = Field(default=0, ge=0, le=100)
    footprint_m2: StrictFloat | None = Field(
        default=None, gt=0, le=10, description="default: the robot's registered footprint"
    )
    at_hall: StrictBool = Field(
        default=False, description="the robot already faces the car's door on the origin floor"
    )


class CancelIn(_In):
    reason: Reason = "cancelled"


class ProgressIn(_In):
    progress: Progress


class ObservationIn(_In):
    observation: Observation
    value: StrictFloat | None = Field(
        default=None,
        ge=-500,
        le=500,
        description="metres, for displacement",
    )


class TransitionOut(BaseModel):
    seq: int
    from_state: RideState | None
    to_state: RideState
    event: str | None
    at: datetime
    actor: str
    cause: str
    detail: dict[str, Any]


class RideOut(BaseModel):
    id: str
    robot_id: str
    client_request_id: str
    origin: str
    destination: str
    target: str | None = Field(description="the floor the car takes the robot to")
    elevator_id: str | None
    state: RideState
    instruction: Instruction
    priority: int
    footprint_m2: float
    robot_at_hall: bool
    failure_reason: str | None
    created_at: datetime
    updated_at: datetime
    history: list[TransitionOut] | None = None

    @classmethod
    def of(cls, ride: Ride, *, history: bool = False) -> RideOut:
        return cls(
            id=ride.id,
            robot_id=ride.robot_id,
            client_request_id=ride.client_request_id,
            origin=ride.origin,
            destination=ride.destination,
            target=ride.target,
            elevator_id=ride.elevator_id,
            state=ride.state,
            instruction=instruction(ride),
            priority=ride.priority,
            footprint_m2=ride.footprint_m2,
            robot_at_hall=ride.robot_at_hall,
            failure_reason=ride.failure_reason,
            created_at=to_datetime(ride.requested_at),
            updated_at=to_datetime(ride.history[-1].at),
            history=[
                TransitionOut(
                    seq=t.seq,
                    from_state=t.from_state,
                    to_state=t.to_state,
                    event=t.event,
                    at=to_datetime(t.at),
                    actor=t.actor,
                    cause=t.cause,
                    detail=t.detail,
                )
                for t in ride.history
            ]
            if history
            else None,
        )
