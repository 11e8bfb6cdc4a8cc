"""The API's field types: what the boundary accepts, strictly, before anything else runs.

- Booleans and numbers are strict: ``true``/``false`` only for a boolean, a JSON number for a
  number (``"yes"``, ``1`` for a boolean, ``true`` or ``"3"`` for a number are refused).
- Every string is bounded and has no control characters (NUL included: PostgreSQL cannot
  store it); ids and floor names have the site file's character set.
- Path and query parameters get the same types, so a bad id is a 422 naming the parameter,
  never a 500 further in; integers in a query are bounded (no number past what the database
  holds).
"""

from __future__ import annotations

import re
from typing import Annotated

from fastapi import Path, Query
from pydantic import AfterValidator, Field

from broker.robots.models import ROBOT_ID_PATTERN

__all__ = [
    "ID_PATTERN",
    "ClientRequestId",
    "DisplayName",
    "ElevatorIdPath",
    "ElevatorIdQuery",
    "Floor",
    "MaxOffset",
    "Printable",
    "Reason",
    "RideIdPath",
    "RobotId",
    "RobotIdPath",
    "RobotIdQuery",
    "StrictFloat",
]

# ids and floor names: the site file's names (`site_model.schema.Name`)
ID_PATTERN = r"^[A-Za-z0-9_.+\-]{1,64}$"
ROBOT_PATTERN = ROBOT_ID_PATTERN
_CONTROL = re.compile(r"[\x00-\x1f\x7f]")
MaxOffset = 1_000_000_000


def _printable(value: str) -> str:
    found = _CONTROL.search(value)
    if found is not None:
        raise ValueError(
            f"control character {found.group()!r} at position {found.start()} is not allowed"
        )
    return value


Printable = AfterValidator(_printable)
ClientRequestId = Annotated[str, Field(min_length=1, max_length=128), Printable]
Reason = Annotated[str, Field(max_length=300), Printable]
DisplayName = Annotated[str, Field(min_length=1, max_length=200), Printable]


Floor = Annotated[str, Field(pattern=ID_PATTERN, examples=["2"])]
RobotId = Annotated[str, Field(pattern=ROBOT_PATTERN, examples=["amr-1"])]
StrictFloat = Annotated[float, Field(strict=True, allow_inf_nan=False)]

RideIdPath = Annotated[str, Path(pattern=ID_PATTERN, description="the ride's id")]
RobotIdPath = Annotated[str, Path(pattern=ROBOT_PATTERN, description="the robot's id")]
ElevatorIdPath = Annotated[str, Path(pattern=ID_PATTERN, description="the elevator's id")]
RobotIdQuery = Annotated[str | None, Query(pattern=ROBOT_PATTERN)]
ElevatorIdQuery = Annotated[str | None, Query(pattern=ID_PATTERN)]
