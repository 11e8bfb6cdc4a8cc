"""Door state and car occupancy from one scan (paper Sections 2.4 and 4.2, Figures 5 and 12).

Three rectangles straddle the sliding door, a third of its width each, derived from the
elevator's waypoints (`robot_agent.elevator_geometry`). The door is an obstacle: the number of
rectangles without scan points says how far it is open. Closed: points in all three;
``opening`` (one third open, also seen while it closes): one empty; two thirds open: two empty;
open: none has points. A rectangle counts as occupied from `min_points` points, so one stray
return does not close a door.

`debounce` filters the per-scan reading: a new state is reported only once it has been read
on `frames` consecutive scans; until then the previous state stands (``None`` at the start).

`car_occupancy` looks into the car through the open door: points in the car's area, shrunk
from its walls, are people or another robot, and the robot must not drive in.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from robot_agent.elevator_geometry import ElevatorGeometry

__all__ = [
    "CarOccupancy",
    "Debounced",
    "DoorReading",
    "DoorState",
    "OccupancyReading",
    "car_occupancy",
    "debounce",
    "read_door",
]

FloatArray = NDArray[np.float64]


class DoorState(StrEnum):
    CLOSED = "closed"
    OPENING = "opening"  # one third open (one rectangle empty)
    TWO_THIRDS_OPEN = "two_thirds_open"
    OPEN = "open"

    @classmethod
    def from_empty(cls, empty: int) -> DoorState:
        return (cls.CLOSED, cls.OPENING, cls.TWO_THIRDS_OPEN, cls.OPEN)[empty]


@dataclass(frozen=True)
class DoorReading:
    """One scan's reading: the state and the points counted per rectangle ``(3,)``."""

    state: DoorState
    counts: NDArray[np.int64]


def read_door(
    scan_in_map: FloatArray, elevator: ElevatorGeometry, *, min_points: int = 2
) -> DoorReading:
    """The door state seen in scan points ``(N, 2)`` in the map frame (N may be 0)."""
    counts = elevator.door_rectangles.counts(np.asarray(scan_in_map, dtype=np.float64))
    empty = int(np.count_nonzero(counts < min_points))
    return DoorReading(DoorState.from_empty(empty), counts)


@dataclass(frozen=True)
class Debounced:
    """The filter's state: what is reported, and the candidate seen `streak` scans in a row."""

    reported: DoorState | None = None
    candidate: DoorState | None = None
    streak: int = 0


def debounce(previous: Debounced, reading: DoorState, *, frames: int = 3) -> Debounced:
    """The filter after one more per-scan `reading`: pure, no I/O."""
    streak = previous.streak + 1 if reading == previous.candidate else 1
    reported = reading if streak >= frames else previous.reported
    return Debounced(reported=reported, candidate=reading, streak=streak)


class CarOccupancy(StrEnum):
    CLEAR = "clear"
    CROWDED = "crowded"  # people or a robot inside: do not drive in
    UNKNOWN = "unknown"  # the door is not fully open: the car cannot be seen


@dataclass(frozen=True)
class OccupancyReading:
    occupancy: CarOccupancy
    points: int  # scan points inside the occupancy area


def car_occupancy(
    scan_in_map: FloatArray,
    elevator: ElevatorGeometry,
    door: DoorState | None,
    *,
    min_points: int = 3,
) -> OccupancyReading:
    """Whether the car is clear to board, from scan points ``(N, 2)`` in the map frame."""
    points = int(elevator.occupancy_area.counts(np.asarray(scan_in_map, dtype=np.float64))[0])
    if door is not DoorState.OPEN:
        return OccupancyReading(CarOccupancy.UNKNOWN, points)
    crowded = points >= min_points
    return OccupancyReading(CarOccupancy.CROWDED if crowded else CarOccupancy.CLEAR, points)
