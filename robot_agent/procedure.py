"""How a robot follows its ride: the paper's procedure (Tables 2-4) driven by the broker.

A pure state machine, no I/O and no clock: `RideProcedure.step(ride, seen)` takes what the
broker last reported of the ride (`RideView`: its ``instruction`` and ``state`` strings, the
REST API's values, docs/api.md) and what the robot perceives (`Seen`: the door as its own
detector sees it, whether it reached the waypoint it drives to, a crowded car, its height),
and returns the next procedure and what to do (`Output.actions`) and tell the broker
(`Output.reports`). The agent, the fleet simulation and the tests run the same machine.

    to_hall --arrived--> at_hall --enter--> entering --arrived--> inside --exit--> exiting
      (report at_hall)    (report door_open)  (report entered,     (report door   (report exited)
                                               turn to the door)    closed/opening) --> out
    any phase --done/abort--> over

Where the paper's robot took the first door opening after the door closed as its arrival
(step 11), this one stays inside until the broker says ``exit``: a stop for people on the way
is only reported (``door_opening``), never left at.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import StrEnum

__all__ = [
    "Action",
    "DriveTo",
    "Instruction",
    "ObservationKind",
    "Observe",
    "Output",
    "Phase",
    "Progress",
    "ProgressReport",
    "Report",
    "RideProcedure",
    "RideView",
    "Seen",
    "TurnToDoor",
    "Waypoint",
]


class Instruction(StrEnum):
    """The broker's ``instruction`` of a ride (docs/api.md, "What the robot is told")."""

    go_to_hall = "go_to_hall"
    wait_at_hall = "wait_at_hall"
    enter = "enter"
    stay_in_car = "stay_in_car"
    exit = "exit"
    done = "done"
    abort = "abort"


class Progress(StrEnum):
    """Progress reports (``POST /rides/{id}/progress``)."""

    at_hall = "at_hall"
    entered = "entered"
    exited = "exited"
    crowded = "crowded"


class ObservationKind(StrEnum):
    """Observations (``POST /rides/{id}/observations``)."""

    door_open = "door_open"
    door_opening = "door_opening"
    door_closed = "door_closed"
    displacement = "displacement"


class Waypoint(StrEnum):
    outside = "outside"  # facing the car's door in the hall (WP-E1)
    inside = "inside"  # inside the car (WP-E1I)


class Phase(StrEnum):
    to_hall = "to_hall"  # driving to the outside waypoint of the origin floor
    at_hall = "at_hall"  # at the outside waypoint, watching the door
    entering = "entering"  # driving in (paper step 6)
    inside = "inside"  # in the car, facing the door (steps 9-11)
    exiting = "exiting"  # driving out (step 13)
    out = "out"  # out at the outside waypoint of the target floor, exited reported
    over = "over"  # the ride ended (done, or abort: then `stranded` if still in the car)


@dataclass(frozen=True, slots=True)
class DriveTo:
    waypoint: Waypoint


@dataclass(frozen=True, slots=True)
class TurnToDoor:
    """Rotate 180 degrees to face the door (paper step 9)."""


Action = DriveTo | TurnToDoor


@dataclass(frozen=True, slots=True)
class ProgressReport:
    progress: Progress


@dataclass(frozen=True, slots=True)
class Observe:
    observation: ObservationKind
    value: float | None = None


Report = ProgressReport | Observe


@dataclass(frozen=True, slots=True)
class Output:
    actions: tuple[Action, ...] = ()
    reports: tuple[Report, ...] = ()


@dataclass(frozen=True, slots=True)
class RideView:
    """The ride as the broker last reported it: ``instruction`` and ``state`` (its values)."""

    instruction: Instruction
    state: str = ""


@dataclass(frozen=True, slots=True)
class Seen:
    """What the robot perceives now.

    `door_open`: the car's door as the robot's detector sees it (in the hall: the door of its
    car on this floor), None when it cannot tell; `arrived`: it reached the waypoint it was
    sent to; `crowded`: the car at the door is too full to enter; `height_m`: its altitude
    (barometer, IMU), None without such a sensor.
    """

    door_open: bool | None = None
    arrived: bool = False
    crowded: bool = False
    height_m: float | None = None


@dataclass(frozen=True, slots=True)
class RideProcedure:
    phase: Phase = Phase.to_hall
    door_open: bool | None = None  # the door as last seen
    reported_open_in: str | None = None  # ride state the hall sighting was last reported in
    crowded_in: str | None = None  # ride state `crowded` was last reported in
    closed_height_m: float | None = None  # height when the door last closed
    stranded: bool = False  # the ride ended (abort) with the robot still in the car

    @classmethod
    def start(cls, *, at_hall: bool) -> tuple[RideProcedure, Output]:
        """A new ride: the robot is at the hall already (it asked with ``at_hall``) or not."""
        if at_hall:
            return cls(Phase.at_hall), Output()
        return cls(Phase.to_hall), Output(actions=(DriveTo(Waypoint.outside),))

    def step(self, ride: RideView, seen: Seen) -> tuple[RideProcedure, Output]:
        if self.phase is Phase.over:
            return self, Output()
        if ride.instruction in (Instruction.done, Instruction.abort):
            in_car = self.phase in (Phase.entering, Phase.inside)
            return replace(self, phase=Phase.over, stranded=in_car), Output()
        match self.phase:
            case Phase.to_hall:
                return self._to_hall(seen)
            case Phase.at_hall:
                return self._at_hall(ride, seen)
            case Phase.entering:
                return self._entering(seen)
            case Phase.inside:
                return self._inside(ride, seen)
            case Phase.exiting:
                return self._exiting(seen)
        return self, Output()  # out: waiting for `done`

    # -- the phases ------------------------------------------------------------------------
    def _to_hall(self, seen: Seen) -> tuple[RideProcedure, Output]:
        if not seen.arrived:
            return self, Output()
        at_hall = ProgressReport(Progress.at_hall)
        return replace(self, phase=Phase.at_hall, door_open=seen.door_open), Output(
            reports=(at_hall,)
        )

    def _at_hall(self, ride: RideView, seen: Seen) -> tuple[RideProcedure, Output]:
        """Steps 3-5: watch the door; the broker holds it and says ``enter``."""
        if ride.instruction is Instruction.enter:
            if seen.crowded and self.crowded_in != ride.state:
                return self._crowded(ride)
            return replace(self, phase=Phase.entering, door_open=seen.door_open), Output(
                actions=(DriveTo(Waypoint.inside),)
            )
        reports: tuple[Report, ...] = ()
        state = self
        if ride.instruction is Instruction.wait_at_hall and seen.door_open:
            if seen.crowded and self.crowded_in != ride.state:
                return self._crowded(ride)
            # a new opening, or one the broker has not heard of in this state of the ride
            if not self.door_open or self.reported_open_in != ride.state:
                reports = (Observe(ObservationKind.door_open),)
                state = replace(state, reported_open_in=ride.state)
        return replace(state, door_open=seen.door_open), Output(reports=reports)

    def _crowded(self, ride: RideView) -> tuple[RideProcedure, Output]:
        state = replace(self, phase=Phase.at_hall, crowded_in=ride.state)
        return state, Output(reports=(ProgressReport(Progress.crowded),))

    def _entering(self, seen: Seen) -> tuple[RideProcedure, Output]:
        if not seen.arrived:
            return replace(self, door_open=_known(seen.door_open, self.door_open)), Output()
        state = replace(self, phase=Phase.inside, door_open=_known(seen.door_open, True))
        return state, Output(actions=(TurnToDoor(),), reports=(ProgressReport(Progress.entered),))

    def _inside(self, ride: RideView, seen: Seen) -> tuple[RideProcedure, Output]:
        """Steps 9-11 without the paper's mistake: report the door, leave only on ``exit``."""
        if ride.instruction is Instruction.exit:
            return replace(self, phase=Phase.exiting), Output(actions=(DriveTo(Waypoint.outside),))
        if ride.instruction is not Instruction.stay_in_car:  # a late view: report nothing yet
            return self, Output()
        if seen.door_open is None or seen.door_open == self.door_open:
            return self, Output()
        state = replace(self, door_open=seen.door_open)
        if not seen.door_open:
            closed = Observe(ObservationKind.door_closed)
            return replace(state, closed_height_m=seen.height_m), Output(reports=(closed,))
        reports: list[Report] = []
        if seen.height_m is not None and self.closed_height_m is not None:
            moved = seen.height_m - self.closed_height_m
            reports.append(Observe(ObservationKind.displacement, moved))
        reports.append(Observe(ObservationKind.door_opening))
        return replace(state, closed_height_m=None), Output(reports=tuple(reports))

    def _exiting(self, seen: Seen) -> tuple[RideProcedure, Output]:
        if not seen.arrived:
            return self, Output()
        return replace(self, phase=Phase.out), Output(reports=(ProgressReport(Progress.exited),))


def _known(seen: bool | None, before: bool | None) -> bool | None:
    return before if seen is None else seen
