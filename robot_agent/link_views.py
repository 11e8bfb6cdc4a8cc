"""What the broker sends a robot over zenoh, parsed and validated (docs/robot-api.md): rides,
cars, the emulator's ground truth; and the link's errors. Imports nothing of the broker.

Each view is a frozen dataclass validated from the broker's JSON by pydantic; fields the broker
adds later are ignored (protocol v1 grows only by new fields)."""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from datetime import datetime
from typing import Any, TypeVar

from pydantic import TypeAdapter, ValidationError

from robot_agent.procedure import Instruction

__all__ = [
    "BadReply",
    "BrokerError",
    "BrokerUnreachable",
    "ElevatorInfo",
    "FloorInfo",
    "LinkError",
    "RideInfo",
    "Transition",
    "Truth",
    "check_id",
    "parse_elevator",
    "parse_ride",
    "parse_truth",
]

T = TypeVar("T")
_ID = re.compile(r"[A-Za-z0-9_.+\-]{1,64}")  # ids in keys: the site file's names
TERMINAL = frozenset({"completed", "cancelled", "failed", "expired"})


class LinkError(Exception):
    """Root of the link's errors::

    LinkError
    ├── BrokerError        the broker answered with an error (code, status, message)
    ├── BrokerUnreachable  no answer in time, or no broker to connect to
    └── BadReply           an answer that is not protocol v1
    """


class BrokerError(LinkError):
    def __init__(self, code: str, status: int, message: str) -> None:
        super().__init__(f"{code} ({status}): {message}")
        self.code, self.status, self.message = code, status, message


class BrokerUnreachable(LinkError):
    pass


class BadReply(LinkError):
    pass


@dataclass(frozen=True, slots=True)
class Transition:
    seq: int
    from_state: str | None
    to_state: str
    event: str | None
    at: datetime
    actor: str
    cause: str
    detail: dict[str, Any]


@dataclass(frozen=True, slots=True)
class RideInfo:
    """A ride as the broker shows it (its ``RideOut``); unknown fields are ignored (v1 grows
    only by new fields). `history` only from `BrokerLink.ride`."""

    id: str
    robot_id: str
    client_request_id: str
    state: str
    instruction: Instruction
    elevator_id: str | None
    origin: str
    destination: str
    target: str | None
    priority: int
    footprint_m2: float
    robot_at_hall: bool
    failure_reason: str | None
    created_at: datetime
    updated_at: datetime
    history: tuple[Transition, ...] | None = None

    @property
    def terminal(self) -> bool:
        return self.state in TERMINAL


@dataclass(frozen=True, slots=True)
class FloorInfo:
    value: str | None
    confidence: float
    source: str


@dataclass(frozen=True, slots=True)
class ElevatorInfo:
    """A car as the broker shows it (part of its ``ElevatorOut``)."""

    id: str
    mode: str
    health: str
    assignable: bool
    phase: str
    door: str
    door_held: bool
    motion: str
    floor: FloorInfo
    riders: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class Truth:
    """An emulated car's ground truth (simulation only); `elevator_id` from the key."""

    elevator_id: str
    t: float
    floor: str | None
    position_m: float
    door_fraction: float
    moving: bool
    direction: str | None
    load: int = 0  # people in the car


def _parser(kind: type[T]) -> Callable[[bytes | Mapping[str, Any]], T]:
    adapter = TypeAdapter(kind)

    def parse(data: bytes | Mapping[str, Any]) -> T:
        try:
            if isinstance(data, bytes | bytearray):
                return adapter.validate_json(data, strict=True)
            return adapter.validate_python(data, strict=False)
        except ValidationError as exc:
            raise BadReply(f"not a {kind.__name__}: {exc}") from None

    return parse


parse_ride = _parser(RideInfo)
parse_elevator = _parser(ElevatorInfo)
parse_truth = _parser(Truth)


def check_id(name: str, value: str) -> str:
    """`value` if it can be a part of a key (the site file's names), else `ValueError`."""
    if not isinstance(value, str) or not _ID.fullmatch(value):
        raise ValueError(f"{name} {value!r} must be 1-64 letters, digits, '_', '.', '+' or '-'")
    return value
