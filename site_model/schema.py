"""The site file: one YAML file that describes a building.

It names the floors (with their elevation), the elevators (floors served, capacity, door and
travel timing, the adapter that reaches their button device) and, per floor, the map file, the
simulation geometry and the named waypoints. Each elevator has an outside waypoint (facing the
door, centred, ``WP-E1``) and an inside waypoint (``WP-E1I``) on every floor it serves; the door
rectangles of the robot's door detector are derived from those two poses and the car size.

The models here validate a site's content (field ranges and checks across fields); reading a
file is `site_model.loader`'s. The format is specified in ``docs/site-file.md``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    field_validator,
    model_validator,
)

__all__ = [
    "AdapterSpec",
    "Capacity",
    "ElevatorSpec",
    "FloorSpec",
    "MqttAdapterSpec",
    "NoAdapterSpec",
    "Site",
    "TcpAdapterSpec",
    "Timing",
    "Waypoint",
]

Name = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.+\-]+$")]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Waypoint(_Model):
    """A pose on a floor's map frame: metres and radians (counter-clockwise from +x)."""

    x: float = Field(allow_inf_nan=False)
    y: float = Field(allow_inf_nan=False)
    theta: float = Field(default=0.0, allow_inf_nan=False)


class FloorSpec(_Model):
    name: Name
    elevation: float = Field(allow_inf_nan=False, description="height of the floor level, m")
    map: str | None = Field(default=None, description="point-cloud map file, relative to the site")
    geometry: str | None = Field(
        default=None, description="wall geometry for simulation, relative to the site file"
    )
    waypoints: dict[Name, Waypoint] = Field(default_factory=dict)


class Capacity(_Model):
    """What a car can take: robot slots and/or free floor area (robot footprints)."""

    robots: int | None = Field(default=None, ge=1, le=64)
    area_m2: float | None = Field(default=None, gt=0, le=100)

    @model_validator(mode="after")
    def _one_at_least(self) -> Capacity:
        if self.robots is None and self.area_m2 is None:
            raise ValueError("give robots, area_m2 or both")
        return self


class Timing(_Model):
    """Hints on how the car moves; the broker learns the real figures per car from rides."""

    door_open_s: float = Field(default=2.5, gt=0, le=30)
    door_close_s: float = Field(default=3.0, gt=0, le=30)
    door_dwell_s: float = Field(default=4.0, ge=0, le=60)
    speed_mps: float = Field(default=1.0, gt=0, le=20)
    accel_mps2: float = Field(default=0.8, gt=0, le=5)


class TcpAdapterSpec(_Model):
    type: Literal["tcp"]
    host: str = Field(min_length=1)
    port: int = Field(ge=1, le=65535)


class MqttAdapterSpec(_Model):
    type: Literal["mqtt"]
    host: str = Field(default="127.0.0.1", min_length=1)
    port: int = Field(default=1883, ge=1, le=65535)
    device_id: Name
    topic_prefix: str = Field(default="elevators", min_length=1, pattern=r"^[^#+]+$")


class NoAdapterSpec(_Model):
    """A car the broker knows about but cannot command (no device fitted)."""

    type: Literal["none"]


AdapterSpec = Annotated[
    TcpAdapterSpec | MqttAdapterSpec | NoAdapterSpec, Field(discriminator="type")
]


class ElevatorSpec(_Model):
    id: Name
    floors: list[Name] = Field(min_length=2)
    capacity: Capacity
    timing: Timing = Field(default_factory=Timing)
    adapter: AdapterSpec
    feedback: bool = Field(
        default=False, description="the device reports floor and door state (modern elevators)"
    )
    outside_waypoint: Name = Field(description="waypoint facing the door, on every served floor")
    inside_waypoint: Name = Field(description="waypoint inside the car, on every served floor")
    door_width_m: float = Field(default=0.9, gt=0.3, le=5)
    car_width_m: float = Field(default=1.4, gt=0.3, le=10)
    car_depth_m: float = Field(default=1.4, gt=0.3, le=10)

    @field_validator("floors")
    @classmethod
    def _unique_floors(cls, floors: list[str]) -> list[str]:
        if len(set(floors)) != len(floors):
            raise ValueError("a floor is listed twice")
        return floors


class Site(_Model):
    """A validated site. `base_dir` is where relative paths in the file are resolved."""

    name: Name
    floors: list[FloorSpec] = Field(min_length=1)
    elevators: list[ElevatorSpec] = Field(default_factory=list)
    base_dir: Path = Field(default=Path("."), exclude=True)

    @model_validator(mode="after")
    def _cross_references(self) -> Site:
        names = [f.name for f in self.floors]
        if len(set(names)) != len(names):
            raise ValueError("floors: a floor name is used twice")
        ids = [e.id for e in self.elevators]
        if len(set(ids)) != len(ids):
            raise ValueError("elevators: an elevator id is used twice")
        by_name = {f.name: f for f in self.floors}
        for i, elevator in enumerate(self.elevators):
            for floor in elevator.floors:
                if floor not in by_name:
                    raise ValueError(f"elevators.{i}.floors: floor {floor!r} is not declared")
                waypoints = by_name[floor].waypoints
                for wp in (elevator.outside_waypoint, elevator.inside_waypoint):
                    if wp not in waypoints:
                        raise ValueError(
                            f"elevators.{i}: waypoint {wp!r} is missing on floor {floor!r}"
                        )
                outside = waypoints[elevator.outside_waypoint]
                inside = waypoints[elevator.inside_waypoint]
                # the door lies car_depth/2 before the inside waypoint: the outside one must be
                # beyond it, in the hall
                gap = math.hypot(inside.x - outside.x, inside.y - outside.y)
                if gap <= elevator.car_depth_m / 2 + 0.1 + 1e-9:
                    raise ValueError(
                        f"elevators.{i}: {elevator.outside_waypoint} and "
                        f"{elevator.inside_waypoint} on floor {floor!r} are {gap:.2f} m apart; "
                        f"the outside one must be more than car_depth_m/2 + 0.1 m "
                        f"({elevator.car_depth_m / 2 + 0.1:.2f} m) from the inside one"
                    )
        return self

    def floor(self, name: str) -> FloorSpec:
        for floor in self.floors:
            if floor.name == name:
                return floor
        raise KeyError(name)

    def elevator(self, elevator_id: str) -> ElevatorSpec:
        for elevator in self.elevators:
            if elevator.id == elevator_id:
                return elevator
        raise KeyError(elevator_id)

    def resolve(self, relative: str) -> Path:
        """A path named in the site file, resolved against the file's folder."""
        return (self.base_dir / relative).resolve()
