"""Errors of the domain core.

DomainError
 ├── IllegalTransition     a ride event that its current state does not allow (HTTP 409)
 ├── UnknownFloor          a floor that the site does not declare (HTTP 422)
 ├── NoCarServes           no car of the site serves both floors of a ride (HTTP 422)
 ├── SameFloor             a ride whose origin is its destination (HTTP 422)
 ├── NoCarInService        every car serving the floors is in fire mode (HTTP 409)
 ├── UnknownElevator       an elevator id that the site does not declare (HTTP 404)
 ├── UnknownRide           a ride id the dispatcher does not hold (HTTP 404)
 ├── NotRideOwner          a robot acting on another robot's ride (HTTP 403)
 ├── RequestConflict       a client request id re-sent with different content (HTTP 409)
 └── RobotBusy             a robot asking for a second ride while one is active (HTTP 409)
"""

from __future__ import annotations


class DomainError(Exception):
    """Root of the domain core's errors."""


class IllegalTransition(DomainError):
    def __init__(self, *, ride_id: str, state: str, event: str) -> None:
        super().__init__(f"ride {ride_id} is {state}: event '{event}' is not allowed")
        self.ride_id = ride_id
        self.state = state
        self.event = event


class UnknownFloor(DomainError):
    def __init__(self, floor: str) -> None:
        super().__init__(f"floor {floor!r} is not declared in the site file")
        self.floor = floor


class NoCarServes(DomainError):
    def __init__(self, origin: str, destination: str) -> None:
        super().__init__(f"no elevator serves both floor {origin!r} and floor {destination!r}")


class UnknownElevator(DomainError):
    def __init__(self, elevator_id: str) -> None:
        super().__init__(f"elevator {elevator_id!r} is not declared in the site file")
        self.elevator_id = elevator_id


class UnknownRide(DomainError):
    def __init__(self, ride_id: str) -> None:
        super().__init__(f"ride {ride_id!r} does not exist")
        self.ride_id = ride_id


class NotRideOwner(DomainError):
    def __init__(self, ride_id: str, robot_id: str) -> None:
        super().__init__(f"ride {ride_id} does not belong to robot {robot_id!r}")


class RequestConflict(DomainError):
    def __init__(self, client_request_id: str) -> None:
        super().__init__(
            f"client request id {client_request_id!r} was already used for a different ride"
        )


class RobotBusy(DomainError):
    def __init__(self, robot_id: str, ride_id: str) -> None:
        super().__init__(f"robot {robot_id!r} already has an active ride {ride_id}")
        self.ride_id = ride_id


class SameFloor(DomainError):
    def __init__(self, floor: str) -> None:
        super().__init__(f"origin and destination are the same floor {floor!r}")


class NoCarInService(DomainError):
    def __init__(self, origin: str, destination: str) -> None:
        super().__init__(
            f"every elevator serving floors {origin!r} and {destination!r} is in fire mode: "
            "no new rides start"
        )
