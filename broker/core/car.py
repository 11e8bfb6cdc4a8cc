"""The live state of one car as the broker knows it, and what the core needs to plan for it.

`CarSpec` is the core's own summary of an elevator of the site file (floors, elevations,
capacity, timing, whether it takes commands), built once by `car_spec`; nothing else in the
core reads the site file's classes of a car.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from types import MappingProxyType

from broker.core.floors import FloorEstimate, FloorEstimator
from broker.core.holds import HoldBook, HoldCaps
from broker.core.inputs import DoorState, Health
from broker.core.planner import CarProfile, Stop
from site_model import ElevatorSpec, Site


class Mode(StrEnum):
    normal = "normal"
    out_of_service = "out_of_service"  # no new rides; riders leave at the next floor
    fire = "fire"  # fire or emergency: the same, and said so to the robots
    operator_hold = "operator_hold"  # no new rides; riders finish their ride


class Phase(StrEnum):
    idle = "idle"  # nothing pressed by the broker
    travelling = "travelling"  # the broker pressed the next stop's floor and waits for it
    at_stop = "at_stop"  # verified at the next stop; robots board and leave


class Motion(StrEnum):
    stopped = "stopped"
    travelling = "travelling"
    unknown = "unknown"


@dataclass(frozen=True, slots=True)
class CarSpec:
    """What the core needs to plan for a car: built from the site file by `car_spec`."""

    id: str
    floors: tuple[str, ...]  # as the site file lists them
    elevations: Mapping[str, float]  # floor -> metres
    robots: int | None  # robot slots, None if only the area limits them
    area_m2: float | None
    speed_mps: float
    accel_mps2: float
    door_cycle_s: float  # open + dwell + close
    commandable: bool  # it has a device that takes commands (not `adapter: none`)


def car_spec(spec: ElevatorSpec, site: Site) -> CarSpec:
    timing = spec.timing
    return CarSpec(
        id=spec.id,
        floors=tuple(spec.floors),
        elevations=MappingProxyType({f: site.floor(f).elevation for f in spec.floors}),
        robots=spec.capacity.robots,
        area_m2=spec.capacity.area_m2,
        speed_mps=timing.speed_mps,
        accel_mps2=timing.accel_mps2,
        door_cycle_s=timing.door_open_s + timing.door_dwell_s + timing.door_close_s,
        commandable=spec.adapter.type != "none",
    )


@dataclass(slots=True)
class Car:
    spec: CarSpec
    profile: CarProfile
    estimator: FloorEstimator
    holds: HoldBook
    mode: Mode = Mode.normal
    mode_reason: str | None = None
    health: Health = Health.unknown
    door: DoorState = DoorState.unknown
    phase: Phase = Phase.idle
    plan: list[Stop] = field(default_factory=list)
    asked: set[str] = field(default_factory=set)  # floors the broker pressed, not yet served
    # ride -> seconds the rides planned after it delayed it by, in all (at most `max_delay_s`)
    delayed: dict[str, float] = field(default_factory=dict)
    door_held: bool = False
    pressed_at: float = 0.0  # when the broker last pressed the next stop's floor
    unverified_stop: bool = False  # stopped at a floor it could not verify: probe on close
    trip_from: str | None = None  # verified floor the current trip started from
    trip_closed_at: float | None = None

    @property
    def id(self) -> str:
        return self.spec.id

    @property
    def commandable(self) -> bool:
        return self.spec.commandable

    @property
    def usable(self) -> bool:
        """It can take commands now (a device that answers)."""
        return self.commandable and self.health.usable

    @property
    def assignable(self) -> bool:
        """New rides may be given to it: in normal mode, with a device that is connected now
        (a device reconnecting still takes the commands of the rides it has)."""
        return self.commandable and self.health is Health.connected and self.mode is Mode.normal

    @property
    def motion(self) -> Motion:
        """``stopped`` while its door is seen open (a car never moves with an open door),
        ``travelling`` once the door closed on a trip to a pressed floor, else ``unknown``."""
        if self.door in (DoorState.opening, DoorState.open, DoorState.closing):
            return Motion.stopped
        if self.door is DoorState.closed and self.phase is Phase.travelling:
            return Motion.travelling
        return Motion.unknown

    @property
    def floor(self) -> FloorEstimate:
        return self.estimator.estimate()

    def serves(self, *floors: str) -> bool:
        return all(f in self.spec.floors for f in floors)

    def charge(self, delays: Mapping[str, float]) -> None:
        """Count the delays a change of plan made for another ride adds to the planned rides."""
        for ride_id, seconds in delays.items():
            if seconds > 0.0:
                self.delayed[ride_id] = self.delayed.get(ride_id, 0.0) + seconds

    def ride_ids(self) -> list[str]:
        seen: dict[str, None] = {}
        for stop in self.plan:
            for ride_id in (*stop.pickups, *stop.dropoffs):
                seen[ride_id] = None
        return list(seen)


def build_car(spec: CarSpec, caps: HoldCaps, *, transfer_s: float) -> Car:
    elevations = spec.elevations
    ordered = sorted(spec.floors, key=elevations.__getitem__)
    profile = CarProfile(
        elevations=elevations,
        robots=spec.robots,
        area_m2=spec.area_m2,
        speed=spec.speed_mps,
        accel=spec.accel_mps2,
        start_delay_s=1.5,
        door_cycle_s=spec.door_cycle_s,
        transfer_s=transfer_s,
    )
    estimator = FloorEstimator(
        floors=tuple(ordered),
        elevations=tuple(elevations[f] for f in ordered),
        speed=spec.speed_mps,
        accel=spec.accel_mps2,
    )
    return Car(spec=spec, profile=profile, estimator=estimator, holds=HoldBook(caps))
