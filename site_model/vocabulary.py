"""Words every part of the project uses about a building's elevators, defined once.

`DoorState` is the state of a car's door as anything can tell it: the broker's belief, an
adapter's door feedback, the emulated car. (The robot's LIDAR detector reads finer levels of
opening from its three rectangles, `robot_agent.door_state.DoorState`, which map onto these.)
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["DoorState"]


class DoorState(StrEnum):
    closed = "closed"
    opening = "opening"
    open = "open"
    closing = "closing"
    unknown = "unknown"  # nothing tells (a device without door feedback)
