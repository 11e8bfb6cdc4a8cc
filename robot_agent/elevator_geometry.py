"""An elevator's door and car on a floor, derived from its two waypoints alone.

The convention (paper Section 2.4, Figure 5): ``u = unit(inside - outside)`` points into the
car; the door plane is the line through ``inside - u * car_depth / 2`` perpendicular to ``u``;
the door spans ``door_width`` centred on the waypoint line; the car is the rectangle
``car_width x car_depth`` centred on the inside waypoint. ``lateral`` is ``u`` turned -90
degrees (the robot's right when it faces the door). The sliding door opens from the left
(``-lateral``) jamb and its panel retracts to the right.

Three detection rectangles split the door span in thirds (left, middle, right) and straddle
the door plane, reaching 0.12 m into the hall (the robot's pose error, and a hall door in
front of the car's) and 0.06 m into the car (its door's panel): no deeper, as people standing
in the car, behind an open door, must not read as a door panel (a person at the car's front
wall is 0.1 m in from the plane; with 0.12 m, three people made an open door read two thirds
open). The occupancy area is the car shrunk by a margin from its walls. The door zone spans
the whole door, as deep as the rectangles: a robot may leave its points out of ICP
(`robot_agent.icp.localise`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robot_agent.errors import ElevatorGeometryError
from site_model import ElevatorSpec, FloorSpec

__all__ = ["ElevatorGeometry", "Rectangles", "elevator_geometry"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Rectangles:
    """R oriented rectangles: ``centres (R, 2)``, ``axes (2, 2)`` (rows: lateral, u),
    ``half_sizes (R, 2)`` along those axes."""

    centres: FloatArray
    axes: FloatArray
    half_sizes: FloatArray

    def counts(self, points_in_map: FloatArray) -> NDArray[np.int64]:
        """Points ``(N, 2)`` inside each rectangle: ``(R,)``."""
        return self.inside(points_in_map).sum(axis=1)

    def inside(self, points_in_map: FloatArray) -> NDArray[np.bool_]:
        """Whether each point ``(N, 2)`` is inside each rectangle: ``(R, N)``."""
        local = (points_in_map[None, :, :] - self.centres[:, None, :]) @ self.axes.T  # (R,N,2)
        return np.asarray((np.abs(local) <= self.half_sizes[:, None, :]).all(axis=2))

    def inside_any(self, points_in_map: FloatArray) -> NDArray[np.bool_]:
        """Whether each point ``(N, 2)`` is inside any of the rectangles: ``(N,)``."""
        return np.asarray(self.inside(points_in_map).any(axis=0))

    def corners(self) -> FloatArray:
        """Corners ``(R, 4, 2)`` counter-clockwise, for plots."""
        signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64)
        return self.centres[:, None, :] + (signs[None] * self.half_sizes[:, None, :]) @ self.axes


@dataclass(frozen=True)
class ElevatorGeometry:
    """Door and car of one elevator on one floor, in the floor's map frame."""

    elevator_id: str
    outside: FloatArray  # (2,) outside waypoint
    inside: FloatArray  # (2,) inside waypoint
    u: FloatArray  # (2,) unit, into the car
    lateral: FloatArray  # (2,) unit, u turned -90 degrees
    door_centre: FloatArray  # (2,) on the door plane
    door_width_m: float
    door_rectangles: Rectangles  # 3: left, middle, right third
    car: Rectangles  # 1: the car's floor
    occupancy_area: Rectangles  # 1: the car shrunk by the margin
    door_zone: Rectangles  # 1: the whole door span, jamb to jamb, as deep as the rectangles

    def door_segment(self, open_fraction: float) -> FloatArray | None:
        """The closed part of the door ``(2, 2)`` at `open_fraction` (0 closed .. 1 open)."""
        f = float(np.clip(open_fraction, 0.0, 1.0))
        if f >= 1.0:
            return None
        left = self.door_centre - self.lateral * self.door_width_m / 2
        return np.stack(
            (left + self.lateral * f * self.door_width_m, left + self.lateral * self.door_width_m)
        )

    def empty_rectangles_at(self, open_fraction: float) -> int:
        """How many door rectangles the panel leaves entirely uncovered at `open_fraction`."""
        edge = float(np.clip(open_fraction, 0.0, 1.0)) * self.door_width_m - self.door_width_m / 2
        right_edges = (self.door_rectangles.centres - self.door_centre) @ self.lateral
        right_edges = right_edges + self.door_rectangles.half_sizes[:, 0]
        return int(np.count_nonzero(right_edges <= edge))


def elevator_geometry(
    elevator: ElevatorSpec,
    floor: FloorSpec,
    *,
    hall_depth_m: float = 0.12,
    car_depth_in_m: float = 0.06,
    jamb_inset_m: float = 0.04,
    car_margin_m: float = 0.12,
) -> ElevatorGeometry:
    """Derive door, detection rectangles and car of `elevator` on `floor` from its waypoints;
    the rectangles reach `hall_depth_m` from the door plane into the hall, `car_depth_in_m`
    into the car."""
    try:
        wp_out = floor.waypoints[elevator.outside_waypoint]
        wp_in = floor.waypoints[elevator.inside_waypoint]
    except KeyError as exc:
        raise ElevatorGeometryError(
            f"elevator {elevator.id}: waypoint {exc} missing on floor {floor.name}"
        ) from exc
    outside, inside = np.array([wp_out.x, wp_out.y]), np.array([wp_in.x, wp_in.y])
    span = np.hypot(*(inside - outside))
    if not span > elevator.car_depth_m / 2:
        raise ElevatorGeometryError(
            f"elevator {elevator.id} on floor {floor.name}: the outside waypoint is inside the car"
        )
    u = (inside - outside) / span
    lateral = np.array([u[1], -u[0]])
    axes = np.stack((lateral, u))
    width, depth = elevator.door_width_m, elevator.car_depth_m
    door_centre = inside - u * depth / 2
    third = width / 3
    lows = np.array([-width / 2 + jamb_inset_m, -width / 2 + third, -width / 2 + 2 * third])
    highs = np.array([-width / 2 + third, -width / 2 + 2 * third, width / 2 - jamb_inset_m])
    half_depth = (hall_depth_m + car_depth_in_m) / 2
    band_centre = door_centre + u * (car_depth_in_m - hall_depth_m) / 2  # of the depth band
    rect_centres = band_centre + np.outer((lows + highs) / 2, lateral)
    rect_halves = np.column_stack(((highs - lows) / 2, np.full(3, half_depth)))
    car_half = np.array([[elevator.car_width_m / 2, depth / 2]])
    return ElevatorGeometry(
        elevator_id=elevator.id,
        outside=outside,
        inside=inside,
        u=u,
        lateral=lateral,
        door_centre=door_centre,
        door_width_m=width,
        door_rectangles=Rectangles(rect_centres, axes, rect_halves),
        car=Rectangles(inside[None, :], axes, car_half),
        occupancy_area=Rectangles(inside[None, :], axes, car_half - car_margin_m),
        door_zone=Rectangles(band_centre[None, :], axes, np.array([[width / 2, half_depth]])),
    )
