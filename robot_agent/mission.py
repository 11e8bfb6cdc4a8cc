"""Mission files (the paper's Table 5) and their expansion into legs.

A mission is a YAML file, specified in ``docs/missions.md``::

    format: fleet-elevator-broker/mission
    version: 1
    robot: R1                                       # optional
    steps:
      - start_at: {floor: "0", waypoint: WP-OFFICE}
      - move_to: {waypoint: WP-LAB1, floor: "2"}    # floor optional: the current floor
      - goto_floor: "3"                             # ride there, stop at its hall
      - wait: 5                                     # seconds
      - repeat: 3                                   # last step, optional: N passes or forever

`parse_mission` validates the document (pydantic) and then against the site, walking the steps
as the robot would: the first step is ``start_at`` and no other is; every floor and waypoint
exists where the robot will be; a ride has an elevator to take; ``repeat`` is the last step.
Problems raise `MissionError` naming ``steps.<i>.<field>`` (``i`` from 0, as in the file).

`iter_legs` turns a mission into legs: `Drive` (to a waypoint of the current floor), `Ride`
(from a floor to another, with the elevators that can take it) and `Wait`. A ``move_to`` a
waypoint on another floor is a drive to the hall (the outside waypoint of the nearest
commandable elevator serving both floors: ``adapter.type != none``, nearest in a straight line
from where the robot is), the ride, and a drive from that elevator's outside waypoint on the
new floor to the goal; a ``goto_floor`` is the drive to the hall and the ride, the robot left
at the new floor's hall. ``repeat: N`` runs the steps after ``start_at`` N times in all (each
pass from where the last one ended); ``repeat: forever`` without end (`iter_legs` is then an
endless iterator and `plan_legs` refuses it).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import islice
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationError,
    field_validator,
)

from robot_agent.errors import MissionError
from site_model import Site, read_yaml

__all__ = [
    "MISSION_FORMAT",
    "Drive",
    "Leg",
    "Mission",
    "Ride",
    "Wait",
    "iter_legs",
    "load_mission",
    "parse_mission",
    "plan_legs",
]

MISSION_FORMAT = "fleet-elevator-broker/mission"
Name = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.+\-]+$")]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class StartAt(_Model):
    floor: Name
    waypoint: Name


class MoveTo(_Model):
    waypoint: Name
    floor: Name | None = None


class StartAtStep(_Model):
    start_at: StartAt


class MoveToStep(_Model):
    move_to: MoveTo


class GotoFloorStep(_Model):
    goto_floor: Name


class WaitStep(_Model):
    wait: float = Field(gt=0, le=86_400, allow_inf_nan=False)


class RepeatStep(_Model):
    repeat: int | str

    @field_validator("repeat", mode="before")
    @classmethod
    def _passes(cls, value: object) -> object:
        ok = value == "forever" or (
            isinstance(value, int) and not isinstance(value, bool) and 1 <= value <= 1_000_000
        )
        if not ok:
            raise ValueError(
                f"repeat is a number of passes (1 to 1000000) or 'forever', not {value!r}"
            )
        return value


STEP_KINDS = ("start_at", "move_to", "goto_floor", "wait", "repeat")


def _step_kind(raw: Any) -> str | None:
    if isinstance(raw, BaseModel):
        return next(k for k in STEP_KINDS if k in type(raw).model_fields)
    if isinstance(raw, dict) and len(raw) == 1:
        key = next(iter(raw))
        return key if key in STEP_KINDS else None
    return None


Step = Annotated[
    Annotated[StartAtStep, Tag("start_at")]
    | Annotated[MoveToStep, Tag("move_to")]
    | Annotated[GotoFloorStep, Tag("goto_floor")]
    | Annotated[WaitStep, Tag("wait")]
    | Annotated[RepeatStep, Tag("repeat")],
    Discriminator(
        _step_kind,
        custom_error_type="step_kind",
        custom_error_message=f"a step is a mapping with one key of {', '.join(STEP_KINDS)}",
    ),
]


class Mission(_Model):
    format: Literal["fleet-elevator-broker/mission"]
    version: Literal[1]
    robot: Name | None = None
    steps: list[Step] = Field(min_length=1)

    @property
    def passes(self) -> int | None:
        """How many times the steps after ``start_at`` run; None: forever."""
        last = self.steps[-1]
        if isinstance(last, RepeatStep):
            return None if last.repeat == "forever" else int(last.repeat)
        return 1


@dataclass(frozen=True)
class Drive:
    """Drive on `floor` to its waypoint `waypoint`."""

    floor: str
    waypoint: str


@dataclass(frozen=True)
class Ride:
    """Ride from floor `origin` to `destination`; `elevators`: the commandable cars serving
    both, nearest first (the robot waits at the first one's outside waypoint)."""

    origin: str
    destination: str
    elevators: tuple[str, ...]


@dataclass(frozen=True)
class Wait:
    seconds: float


Leg = Drive | Ride | Wait


def _fail(where: str, step: int, fieldname: str, message: str) -> MissionError:
    return MissionError(f"{where}: steps.{step}.{fieldname}: {message}", step=step, field=fieldname)


def _elevators(site: Site, origin: str, destination: str, waypoint: str) -> tuple[str, ...]:
    """Commandable elevators serving both floors, nearest to `waypoint` on `origin` first."""
    here = site.floor(origin).waypoints[waypoint]

    def distance(elevator_id: str) -> float:
        hall = site.floor(origin).waypoints[site.elevator(elevator_id).outside_waypoint]
        return math.hypot(hall.x - here.x, hall.y - here.y)

    serving = [
        e.id
        for e in site.elevators
        if e.adapter.type != "none" and origin in e.floors and destination in e.floors
    ]
    return tuple(sorted(serving, key=lambda e: (distance(e), e)))


def _pass(
    site: Site, mission: Mission, floor: str, waypoint: str, where: str
) -> Iterator[tuple[Leg, str, str]]:
    """The legs of one pass of the steps after ``start_at``, each with where the robot is
    after it (floor, waypoint)."""
    floors = {f.name for f in site.floors}
    for index, step in enumerate(mission.steps):
        if isinstance(step, StartAtStep):
            if index != 0:
                raise _fail(where, index, "start_at", "only the first step may be start_at")
            continue
        if isinstance(step, RepeatStep):
            if index != len(mission.steps) - 1:
                raise _fail(where, index, "repeat", "repeat must be the last step")
            continue
        if isinstance(step, WaitStep):
            yield Wait(step.wait), floor, waypoint
            continue
        if isinstance(step, MoveToStep):
            target, goal, fieldname = step.move_to.floor or floor, step.move_to.waypoint, "move_to"
        else:
            target, goal, fieldname = step.goto_floor, None, "goto_floor"
        if target not in floors:
            name = "move_to.floor" if fieldname == "move_to" else fieldname
            raise _fail(where, index, name, f"floor {target!r} is not in the site")
        if goal is not None and goal not in site.floor(target).waypoints:
            raise _fail(
                where, index, "move_to.waypoint", f"waypoint {goal!r} is not on floor {target!r}"
            )
        if target == floor:
            if goal is None:
                raise _fail(where, index, fieldname, f"the robot is already on floor {floor!r}")
            if goal != waypoint:  # a drive to where the robot is: no leg
                yield Drive(floor, goal), floor, goal
            waypoint = goal
            continue
        elevators = _elevators(site, floor, target, waypoint)
        if not elevators:
            raise _fail(
                where,
                index,
                "move_to.floor" if fieldname == "move_to" else fieldname,
                f"no commandable elevator serves both floor {floor!r} and floor {target!r}",
            )
        hall = site.elevator(elevators[0]).outside_waypoint
        if hall != waypoint:
            yield Drive(floor, hall), floor, hall
        yield Ride(floor, target, elevators), target, hall
        floor, waypoint = target, hall
        if goal is not None and goal != hall:
            yield Drive(floor, goal), floor, goal
            waypoint = goal


def _start(site: Site, mission: Mission, where: str) -> tuple[str, str]:
    first = mission.steps[0]
    if not isinstance(first, StartAtStep):
        raise _fail(where, 0, _step_kind(first) or "", "the first step must be start_at")
    floor, waypoint = first.start_at.floor, first.start_at.waypoint
    if floor not in {f.name for f in site.floors}:
        raise _fail(where, 0, "start_at.floor", f"floor {floor!r} is not in the site")
    if waypoint not in site.floor(floor).waypoints:
        raise _fail(
            where, 0, "start_at.waypoint", f"waypoint {waypoint!r} is not on floor {floor!r}"
        )
    return floor, waypoint


def iter_legs(site: Site, mission: Mission, *, where: str = "mission") -> Iterator[Leg]:
    """The mission's legs in order (endless for ``repeat: forever``)."""
    floor, waypoint = _start(site, mission, where)
    done = 0
    while mission.passes is None or done < mission.passes:
        legs = 0
        for leg, floor_after, waypoint_after in _pass(site, mission, floor, waypoint, where):
            legs += 1
            yield leg
            floor, waypoint = floor_after, waypoint_after
        if legs == 0:
            return  # nothing to repeat
        done += 1


def plan_legs(site: Site, mission: Mission, *, where: str = "mission") -> list[Leg]:
    """Every leg of a finite mission (``repeat: forever`` raises `MissionError`)."""
    if mission.passes is None:
        raise MissionError(
            f"{where}: the mission repeats forever: iterate its legs with iter_legs",
            step=len(mission.steps) - 1,
            field="repeat",
        )
    return list(iter_legs(site, mission, where=where))


def parse_mission(raw: object, site: Site, *, where: str = "mission") -> Mission:
    """A validated mission: the document, then its steps walked on `site` (two passes, so
    that a repeat starting where the first pass ended is checked too)."""
    try:
        mission = Mission.model_validate(raw)
    except ValidationError as exc:
        errors = [(_location(e["loc"]), str(e["msg"])) for e in exc.errors(include_url=False)]
        problems = "; ".join(f"{'.'.join(loc) or '(top level)'}: {msg}" for loc, msg in errors)
        first = errors[0][0]
        in_steps = len(first) > 1 and first[0] == "steps" and first[1].isdigit()
        raise MissionError(
            f"{where}: {problems.replace('Value error, ', '')}",
            step=int(first[1]) if in_steps else None,
            field=(".".join(first[2:]) if in_steps else ".".join(first)) or None,
        ) from exc
    list(islice(iter_legs(site, mission, where=where), 2 * 3 * len(mission.steps)))
    return mission


def _location(loc: tuple[int | str, ...]) -> list[str]:
    """A pydantic error location without the union's tag, which repeats the step's key:
    ``steps.1.move_to.move_to.waypoint`` is ``steps.1.move_to.waypoint``."""
    parts = [str(p) for p in loc]
    if len(parts) > 3 and parts[0] == "steps" and parts[2] == parts[3] in STEP_KINDS:
        del parts[2]
    return parts


def load_mission(path: str | Path, site: Site) -> Mission:
    """Read and validate a mission file against `site`."""
    path = Path(path)
    raw = read_yaml(path, what="mission file", error=MissionError)
    return parse_mission(raw, site, where=str(path))
