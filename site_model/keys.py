"""The zenoh key expressions that both sides build: the broker's robot API (docs/robot-api.md)
and the emulator's ground truth. Imports nothing of ours, so the broker, the emulator and the
robot agent all take their keys from here, and `parse_api_key` is the exact inverse of the
builders.

Robot API, prefix ``fleet/<site>/v1``::

    P/rides/request                     query: ask for a ride
    P/rides/<ride_id>                   query: read a ride (with its history)
    P/rides/<ride_id>/<action>          query: progress | observations | cancel
    P/robots/<robot_id>/heartbeat       query: renew the robot's lease
    P/robots/<robot_id>/alerts          query: an alert for the operators
    P/robots/<robot_id>/rides/<ride_id> publication: the ride at every change
    P/elevators/<elevator_id>           publication: the car at every change

Simulation only: ``sim/<site>/elevators/<elevator_id>/truth``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, Literal

__all__ = [
    "API_VERSION",
    "RIDE_ACTIONS",
    "ApiKey",
    "Route",
    "alert_key",
    "api_prefix",
    "elevator_key",
    "heartbeat_key",
    "parse_api_key",
    "ride_action_key",
    "ride_key",
    "ride_request_key",
    "robot_rides_key",
    "truth_key",
]

API_VERSION: Final = "v1"
RideAction = Literal["progress", "observations", "cancel"]
RIDE_ACTIONS: Final[tuple[RideAction, ...]] = ("progress", "observations", "cancel")
Route = Literal["request", "ride", "progress", "observations", "cancel", "heartbeat", "alert"]


def truth_key(site: str, elevator_id: str) -> str:
    """The emulated car's ground truth (simulation only)."""
    return f"sim/{site}/elevators/{elevator_id}/truth"


def api_prefix(site: str) -> str:
    return f"fleet/{site}/{API_VERSION}"


def ride_request_key(site: str) -> str:
    return f"{api_prefix(site)}/rides/request"


def ride_key(site: str, ride_id: str) -> str:
    return f"{api_prefix(site)}/rides/{ride_id}"


def ride_action_key(site: str, ride_id: str, action: RideAction) -> str:
    if action not in RIDE_ACTIONS:
        raise ValueError(f"a ride action is one of {RIDE_ACTIONS}, not {action!r}")
    return f"{ride_key(site, ride_id)}/{action}"


def heartbeat_key(site: str, robot_id: str) -> str:
    return f"{api_prefix(site)}/robots/{robot_id}/heartbeat"


def alert_key(site: str, robot_id: str) -> str:
    return f"{api_prefix(site)}/robots/{robot_id}/alerts"


def robot_rides_key(site: str, robot_id: str, ride_id: str = "*") -> str:
    """Where the broker publishes the robot's ride (``*``: every ride of the robot)."""
    return f"{api_prefix(site)}/robots/{robot_id}/rides/{ride_id}"


def elevator_key(site: str, elevator_id: str = "*") -> str:
    """Where the broker publishes the car (``*``: every car)."""
    return f"{api_prefix(site)}/elevators/{elevator_id}"


@dataclass(frozen=True, slots=True)
class ApiKey:
    """A query key of the robot API: its route and the id in it (the ride's or the robot's;
    None for ``request``). The id is as written in the key: the caller validates it."""

    route: Route
    id: str | None = None


def parse_api_key(site: str, key: str) -> ApiKey | None:
    """The route of a query key under the site's prefix; None for any other key."""
    prefix = api_prefix(site) + "/"
    if not key.startswith(prefix):
        return None
    parts = key[len(prefix) :].split("/")
    match parts:
        case ["rides", "request"]:
            return ApiKey("request")
        case ["rides", ride_id]:
            return ApiKey("ride", ride_id)
        case ["rides", ride_id, "progress" | "observations" | "cancel" as action]:
            return ApiKey(action, ride_id)
        case ["robots", robot_id, "heartbeat"]:
            return ApiKey("heartbeat", robot_id)
        case ["robots", robot_id, "alerts"]:
            return ApiKey("alert", robot_id)
    return None
