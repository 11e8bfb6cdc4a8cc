"""What the engine hands out of a car: a frozen `CarSnapshot`, taken under the engine's lock.

The elevators package turns it into its API view (`ElevatorOut`); the live store mirrors it as
JSON for other processes. Plain data: no HTTP schema, no I/O.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from typing import Any

from broker.core.car import Car


@dataclass(frozen=True, slots=True)
class FloorSnapshot:
    value: str | None
    confidence: float
    source: str


@dataclass(frozen=True, slots=True)
class CapacitySnapshot:
    robots: int | None
    area_m2: float | None


@dataclass(frozen=True, slots=True)
class StopSnapshot:
    floor: str
    pickups: list[str]
    dropoffs: list[str]


@dataclass(frozen=True, slots=True)
class HoldSnapshot:
    ride_id: str
    expires_at: float  # Unix time: the hold ends then unless renewed (never past the stop's cap)


@dataclass(frozen=True, slots=True)
class CarSnapshot:
    id: str
    floors: list[str]
    mode: str
    mode_reason: str | None
    adapter: str
    health: str
    assignable: bool
    phase: str
    door: str
    door_held: bool
    pressed_floors: list[str]
    motion: str
    holders: list[str]
    holds: list[HoldSnapshot]
    floor: FloorSnapshot
    capacity: CapacitySnapshot
    riders: list[str]
    plan: list[StopSnapshot]

    def as_json(self) -> dict[str, Any]:
        """The car as the API shows it (`ElevatorOut`): times as ISO 8601 in UTC."""
        data = asdict(self)
        data["holds"] = [
            {"ride_id": hold.ride_id, "expires_at": _iso(hold.expires_at)} for hold in self.holds
        ]
        return data


def _iso(unix: float) -> str:
    """Unix time as the API writes it: ``2026-12-14T02:34:17.137271Z``."""
    return datetime.fromtimestamp(unix, UTC).isoformat().replace("+00:00", "Z")


def car_snapshot(
    car: Car, *, adapter: str, riders: list[str], to_wall: Callable[[float], float]
) -> CarSnapshot:
    """The car as it is now; `to_wall` turns the dispatcher's times into Unix time."""
    estimate = car.floor
    return CarSnapshot(
        id=car.id,
        floors=list(car.spec.floors),
        mode=str(car.mode),
        mode_reason=car.mode_reason,
        adapter=adapter,
        health=str(car.health),
        assignable=car.assignable,
        phase=str(car.phase),
        door=str(car.door),
        door_held=car.door_held,
        pressed_floors=sorted(car.asked),
        motion=str(car.motion),
        holders=sorted(car.holds.grants),
        holds=[HoldSnapshot(r, to_wall(until)) for r, until in sorted(car.holds.grants.items())],
        floor=FloorSnapshot(estimate.value, round(estimate.confidence, 4), estimate.source),
        capacity=CapacitySnapshot(car.spec.robots, car.spec.area_m2),
        riders=riders,
        plan=[StopSnapshot(s.floor, list(s.pickups), list(s.dropoffs)) for s in car.plan],
    )
