"""The live state of one car as the broker knows it, and the effects the core asks for."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from broker.core.floors import FloorEstimate, FloorEstimator
from broker.core.holds import HoldBook, HoldCaps
from broker.core.planner import CarProfile, Stop
from broker.core.ride import Ride
from site_model import ElevatorSpec, Site


class Mode(StrEnum):
    normal = "normal"
    out_of_service = "out_of_service"  # no new rides; riders leave at the next floor
    fire = "fire"  # fire or emergency: the same, and said so to the robots
    operator_hold = "operator_hold"  # no new rides; riders finish their ride


class DoorState(StrEnum):
    closed = "closed"
    opening = "opening"
    open = "open"
    closing = "closing"
    unknown = "unknown"


class Phase(StrEnum):
    idle = "idle"  # nothing pressed by the broker
    travelling = "travelling"  # the broker pressed the next stop's floor and waits for it
    at_stop = "at_stop"  # verified at the next stop; robots board and leave


# health values reported by elevator_adapters (AdapterHealth) in which the device takes
# commands (degraded: reconnecting, commands wait for the link up to their time-out)
USABLE_HEALTH = frozenset({"connected", "degraded"})


@dataclass(frozen=True, slots=True)
class PressFloor:
    elevator_id: str
    floor: str


@dataclass(frozen=True, slots=True)
class HoldDoor:
    elevator_id: str


@dataclass(frozen=True, slots=True)
class ReleaseDoor:
    elevator_id: str


@dataclass(frozen=True, slots=True)
class RideChanged:
    ride: Ride


@dataclass(frozen=True, slots=True)
class CarChanged:
    elevator_id: str


Effect = PressFloor | HoldDoor | ReleaseDoor | RideChanged | CarChanged
DeviceCommand = PressFloor | HoldDoor | ReleaseDoor


@dataclass(slots=True)
class Car:
    spec: ElevatorSpec
    profile: CarProfile
    estimator: FloorEstimator
    holds: HoldBook
    mode: Mode = Mode.normal
    mode_reason: str | None = None
    health: str = "unknown"
    door: DoorState = DoorState.unknown
    phase: Phase = Phase.idle
    plan: list[Stop] = field(default_factory=list)
    asked: set[str] = field(default_factory=set)  # floors the broker pressed, not yet served
    promised: dict[str, float] = field(default_factory=dict)  # ride -> completion promised (abs)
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
        return self.spec.adapter.type != "none"

    @property
    def usable(self) -> bool:
        """It can take commands now (a device that answers)."""
        return self.commandable and self.health in USABLE_HEALTH

    @property
    def assignable(self) -> bool:
        """New rides may be given to it: in normal mode, with a device that is connected now
        (a device reconnecting still takes the commands of the rides it has)."""
        return self.commandable and self.health == "connected" and self.mode is Mode.normal

    @property
    def motion(self) -> str:
        """``stopped`` while its door is seen open (a car never moves with an open door),
        ``travelling`` once the door closed on a trip to a pressed floor, else ``unknown``."""
        if self.door in (DoorState.opening, DoorState.open, DoorState.closing):
            return "stopped"
        if self.door is DoorState.closed and self.phase is Phase.travelling:
            return "travelling"
        return "unknown"

    @property
    def floor(self) -> FloorEstimate:
        return self.estimator.estimate()

    def serves(self, *floors: str) -> bool:
        return all(f in self.spec.floors for f in floors)

    def ride_ids(self) -> list[str]:
        seen: dict[str, None] = {}
        for stop in self.plan:
            for ride_id in (*stop.pickups, *stop.dropoffs):
                seen[ride_id] = None
        return list(seen)


def build_car(spec: ElevatorSpec, site: Site, caps: HoldCaps, *, transfer_s: float) -> Car:
    elevations = {f: site.floor(f).elevation for f in spec.floors}
    ordered = sorted(spec.floors, key=elevations.__getitem__)
    timing = spec.timing
    profile = CarProfile(
        elevations=elevations,
        robots=spec.capacity.robots,
        area_m2=spec.capacity.area_m2,
        speed=timing.speed_mps,
        accel=timing.accel_mps2,
        start_delay_s=1.5,
        door_cycle_s=timing.door_open_s + timing.door_dwell_s + timing.door_close_s,
        transfer_s=transfer_s,
    )
    estimator = FloorEstimator(
        floors=tuple(ordered),
        elevations=tuple(elevations[f] for f in ordered),
        speed=timing.speed_mps,
        accel=timing.accel_mps2,
    )
    return Car(spec=spec, profile=profile, estimator=estimator, holds=HoldBook(caps))
