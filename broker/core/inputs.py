"""What robots and devices report to the dispatcher, besides requests and heartbeats."""

from __future__ import annotations

from enum import StrEnum

from site_model import DoorState

__all__ = ["DoorState", "Health", "Observation", "Progress"]


class Progress(StrEnum):
    """A robot's report of where it stands on its ride."""

    at_hall = "at_hall"  # facing the car's door on the origin floor (WP-E1)
    entered = "entered"  # inside the car (WP-E1I)
    exited = "exited"  # out of the car on the target floor (WP-E1)
    crowded = "crowded"  # the car that came is full (people, another robot): not boarding


class Observation(StrEnum):
    """What a robot saw of its car's door, or felt of its height."""

    door_opening = "door_opening"
    door_open = "door_open"
    door_closed = "door_closed"
    displacement = "displacement"  # vertical metres since the door closed (barometer, IMU)


class Health(StrEnum):
    """A car's device as its adapter reports it (the values of `AdapterHealth`)."""

    connecting = "connecting"
    connected = "connected"
    degraded = "degraded"  # reconnecting: commands wait for the link up to their time-out
    unavailable = "unavailable"
    closed = "closed"
    unknown = "unknown"  # nothing reported yet

    @property
    def usable(self) -> bool:
        """The device takes commands."""
        return self in (Health.connected, Health.degraded)
