"""`RideTable`: the live rides by id, indexed by state (and whether the robot is in the hall)
and by robot.

The inputs ask for the rides in some states (the rides waiting in the hall, those assigned,
those aboard a car) and for a robot's rides, on every ride request and heartbeat. Reading every
live ride for that makes each input cost as much as the fleet is large: with a thousand rides
live, most of a request's time. The table keeps both indexes as rides are stored, and answers
in the table's own order (the order the rides were first stored), so that what the inputs decide
does not depend on which index they read.
"""

from __future__ import annotations

from typing import Any, NoReturn

from broker.core.ride import Ride, RideState

__all__ = ["RideTable"]


class RideTable(dict[str, Ride]):
    __slots__ = ("_by_robot", "_by_state", "_next", "_order")

    def __init__(self) -> None:
        super().__init__()
        # (state, robot in the hall) -> rides
        self._by_state: dict[tuple[RideState, bool], dict[str, Ride]] = {
            (s, hall): {} for s in RideState for hall in (False, True)
        }
        self._by_robot: dict[str, dict[str, Ride]] = {}
        self._order: dict[str, int] = {}  # ride -> when it was first stored
        self._next = 0

    def __setitem__(self, ride_id: str, ride: Ride) -> None:
        if ride.id != ride_id:
            raise KeyError(f"ride {ride.id!r} stored as {ride_id!r}")
        old = super().get(ride_id)
        if old is None:
            self._order[ride_id], self._next = self._next, self._next + 1
        else:
            self._unindex(old)
        super().__setitem__(ride_id, ride)
        self._by_state[ride.state, ride.robot_at_hall][ride_id] = ride
        self._by_robot.setdefault(ride.robot_id, {})[ride_id] = ride

    def __delitem__(self, ride_id: str) -> None:
        self._unindex(self[ride_id])
        del self._order[ride_id]
        super().__delitem__(ride_id)

    def pop(self, ride_id: str, *default: Any) -> Any:
        if ride_id in self:
            ride = self[ride_id]
            del self[ride_id]
            return ride
        if default:
            return default[0]
        raise KeyError(ride_id)

    def _unindex(self, ride: Ride) -> None:
        del self._by_state[ride.state, ride.robot_at_hall][ride.id]
        mine = self._by_robot[ride.robot_id]
        del mine[ride.id]
        if not mine:
            del self._by_robot[ride.robot_id]

    def in_states(self, *states: RideState, at_hall: bool | None = None) -> list[Ride]:
        """The rides in any of `states` (whose robot is in the hall or not, if `at_hall` is
        given), in the table's order."""
        halls = (False, True) if at_hall is None else (at_hall,)
        found = [r for s in states for h in halls for r in self._by_state[s, h].values()]
        return sorted(found, key=lambda r: self._order[r.id])

    def of_robot(self, robot_id: str) -> list[Ride]:
        """The robot's rides, in the table's order."""
        return sorted(self._by_robot.get(robot_id, {}).values(), key=lambda r: self._order[r.id])

    # the other ways of changing a dict would bypass the indexes
    def _refuse(self, *_: Any, **__: Any) -> NoReturn:
        raise TypeError("a RideTable changes only by item assignment, del and pop")

    update = setdefault = popitem = clear = __ior__ = _refuse
