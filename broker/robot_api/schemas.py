"""Bodies of the robot API's replies (the inputs are the REST API's: `broker.rides.schemas`)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

from broker.rides.schemas import RideOut


class Empty(BaseModel):
    """The body of a query that takes none: nothing, or ``{}``."""

    model_config = ConfigDict(extra="forbid")


class RideRequested(BaseModel):
    created: bool
    ride: RideOut


class RideReply(BaseModel):
    ride: RideOut
