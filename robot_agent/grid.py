"""Occupancy grids of a floor for planning: walls rasterised, inflated by the robot's radius.

A grid is square cells of side ``cell_m`` (default 0.05 m) from ``origin`` (the corner of cell
``(0, 0)``, map frame), indexed ``[i, j]`` with ``i`` along x and ``j`` along y (as
`robot_agent.freespace`). A cell is **occupied** when a wall crosses it; every wall counts,
glass too (the laser sees through glass, a robot cannot drive through it). Elevator cars are
free space reached through their door openings: the geometry does not draw the doors, so the
opening between the jambs is free, unless door fractions are given (the closed part of each
door is then drawn, as `robot_agent.lidar_sim.World.segments` does).

``clearance`` is the distance from each cell's centre to the nearest occupied cell's centre
(`scipy.ndimage.distance_transform_edt`); a cell is **blocked** (inflated) when the robot, a
circle of ``robot_radius_m`` (0.30 m for the paper's robot) centred there, could touch a wall:
``clearance < robot_radius_m + cell_m / 2`` (the half cell: a wall may lie anywhere in its
cell). Off the grid counts as blocked.

`grid_from_map` builds the same from a point-cloud map made of real scans: occupied where map
points fall; when the map knows its free space (`robot_agent.freespace`), cells no mapping ray
reached are occupied too (the robot does not plan through the unknown), except inside the
given elevators' cars and doors.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import distance_transform_edt

from robot_agent.elevator_geometry import ElevatorGeometry
from robot_agent.geometry import FloorGeometry
from robot_agent.pointmap import PointMap
from robot_agent.survey import FloorScene

__all__ = [
    "CELL_M",
    "ROBOT_RADIUS_M",
    "OccupancyGrid",
    "floor_grid",
    "grid_from_geometry",
    "grid_from_map",
]

FloatArray = NDArray[np.float64]
CELL_M = 0.05
ROBOT_RADIUS_M = 0.30  # the paper's robot, a circle
MARGIN_M = 0.5  # free border around the walls' bounding box


@dataclass(frozen=True)
class OccupancyGrid:
    """Occupied cells ``(nx, ny)`` of side `cell_m` from `origin` ``(2,)``, and, derived,
    ``clearance`` (float64 ``(nx, ny)``, m) and ``blocked`` (bool ``(nx, ny)``, inflated)."""

    occupied: NDArray[np.bool_]
    origin: FloatArray
    cell_m: float = CELL_M
    robot_radius_m: float = ROBOT_RADIUS_M
    clearance: FloatArray = field(init=False, repr=False, compare=False)
    blocked: NDArray[np.bool_] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        occupied = np.asarray(self.occupied, dtype=bool)
        if occupied.ndim != 2 or min(occupied.shape) < 1:
            raise ValueError(f"occupied must be a 2-d grid, got shape {occupied.shape}")
        if not (np.isfinite(self.cell_m) and self.cell_m > 0):
            raise ValueError(f"cell_m must be > 0, got {self.cell_m}")
        if not (np.isfinite(self.robot_radius_m) and self.robot_radius_m >= 0):
            raise ValueError(f"robot_radius_m must be >= 0, got {self.robot_radius_m}")
        if occupied.any():
            clearance = distance_transform_edt(~occupied) * self.cell_m
        else:
            clearance = np.full(occupied.shape, np.inf)
        blocked = clearance < self.robot_radius_m + self.cell_m / 2
        for name, value in (("occupied", occupied), ("clearance", clearance), ("blocked", blocked)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "origin", np.asarray(self.origin, dtype=np.float64).reshape(2))

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.occupied.shape[0]), int(self.occupied.shape[1])

    def cells(self, points: FloatArray) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
        """Cell indices ``(N, 2)`` of points ``(N, 2)`` (map frame) and whether each is on the
        grid ``(N,)``; off-grid indices are clipped to the border."""
        ij = np.floor((np.asarray(points, dtype=np.float64) - self.origin) / self.cell_m)
        nx, ny = self.shape
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
        ij = np.clip(ij, 0, [nx - 1, ny - 1]).astype(np.intp)
        return ij, inside

    def centres(self, ij: NDArray[np.intp]) -> FloatArray:
        """Centres ``(N, 2)`` (map frame) of cells ``(N, 2)``."""
        return self.origin + (np.asarray(ij, dtype=np.float64) + 0.5) * self.cell_m

    def is_blocked(self, points: FloatArray) -> NDArray[np.bool_]:
        """Whether a robot centred at each point ``(N, 2)`` could touch a wall (off grid: yes)."""
        ij, inside = self.cells(points)
        return self.blocked[ij[:, 0], ij[:, 1]] | ~inside

    def clearance_at(self, points: FloatArray) -> FloatArray:
        """Clearance ``(N,)`` (m) at points ``(N, 2)``; 0 off the grid."""
        ij, inside = self.cells(points)
        return np.where(inside, self.clearance[ij[:, 0], ij[:, 1]], 0.0)

    def free_centres(self) -> FloatArray:
        """Centres ``(F, 2)`` of every cell that is not blocked."""
        return self.centres(np.argwhere(~self.blocked))


def _frame(low: FloatArray, high: FloatArray, cell_m: float) -> tuple[FloatArray, int, int]:
    origin = np.floor((low - MARGIN_M) / cell_m) * cell_m
    nx, ny = np.ceil((high + MARGIN_M - origin) / cell_m).astype(int).tolist()
    return origin, int(nx), int(ny)


def _rasterise(segments: FloatArray, origin: FloatArray, shape: tuple[int, int], cell_m: float):
    """Occupied ``(nx, ny)``: every cell segments ``(S, 2, 2)`` cross (samples every cell/4)."""
    occupied = np.zeros(shape, dtype=bool)
    if segments.shape[0] == 0:
        return occupied
    a, b = segments[:, 0], segments[:, 1]
    counts = np.maximum(1, np.ceil(np.hypot(*(b - a).T) / (cell_m / 4)).astype(np.intp)) + 1
    seg = np.repeat(np.arange(segments.shape[0]), counts)
    rank = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    t = (rank / (counts[seg] - 1))[:, None]
    samples = a[seg] + t * (b[seg] - a[seg])
    ij = np.floor((samples - origin) / cell_m).astype(np.intp)
    keep = (ij >= 0).all(axis=1) & (ij[:, 0] < shape[0]) & (ij[:, 1] < shape[1])
    occupied[ij[keep, 0], ij[keep, 1]] = True
    return occupied


def grid_from_geometry(
    geometry: FloorGeometry,
    *,
    elevators: Sequence[ElevatorGeometry] = (),
    door_fractions: Mapping[str, float] | None = None,
    cell_m: float = CELL_M,
    robot_radius_m: float = ROBOT_RADIUS_M,
) -> OccupancyGrid:
    """The grid of a floor's walls and glass; elevator doors open unless `door_fractions`
    (``elevator_id -> 0 closed .. 1 open``; an elevator missing from it: closed) is given."""
    segments = np.concatenate((geometry.walls, geometry.glass)).reshape(-1, 2, 2)
    if door_fractions is not None:
        doors = [e.door_segment(door_fractions.get(e.elevator_id, 0.0)) for e in elevators]
        closed = [d for d in doors if d is not None]
        if closed:
            segments = np.concatenate((segments, np.stack(closed)))
    if segments.shape[0] == 0:
        raise ValueError("the geometry has no walls to make a grid of")
    points = segments.reshape(-1, 2)
    origin, nx, ny = _frame(points.min(axis=0), points.max(axis=0), cell_m)
    occupied = _rasterise(segments, origin, (nx, ny), cell_m)
    return OccupancyGrid(occupied, origin, cell_m, robot_radius_m)


def grid_from_map(
    point_map: PointMap,
    *,
    elevators: Sequence[ElevatorGeometry] = (),
    cell_m: float = CELL_M,
    robot_radius_m: float = ROBOT_RADIUS_M,
) -> OccupancyGrid:
    """The grid of a point-cloud map: cells holding map points, and, when the map knows its
    free space, the cells no mapping ray reached, but for the `elevators`' cars and doors."""
    points = point_map.points_in_map
    origin, nx, ny = _frame(points.min(axis=0), points.max(axis=0), cell_m)
    occupied = np.zeros((nx, ny), dtype=bool)
    ij = np.floor((points - origin) / cell_m).astype(np.intp)
    occupied[ij[:, 0], ij[:, 1]] = True
    free = point_map.free_space
    if free is not None:
        centres = origin + (np.argwhere(np.ones((nx, ny), dtype=bool)) + 0.5) * cell_m
        index, inside = free.cells(centres[:, 0] + 1j * centres[:, 1])
        seen = (free.hits.reshape(-1).astype(np.int64) + free.misses.reshape(-1)).take(index) > 0
        unknown = ~(seen & inside)
        for elevator in elevators:
            unknown &= ~elevator.car.inside_any(centres) & ~elevator.door_zone.inside_any(centres)
        occupied |= unknown.reshape(nx, ny)
    return OccupancyGrid(occupied, origin, cell_m, robot_radius_m)


def floor_grid(
    scene: FloorScene,
    *,
    door_fractions: Mapping[str, float] | None = None,
    cell_m: float = CELL_M,
    robot_radius_m: float = ROBOT_RADIUS_M,
) -> OccupancyGrid:
    """The grid of a floor scene (`robot_agent.survey.floor_scene`) from its geometry."""
    return grid_from_geometry(
        scene.geometry,
        elevators=scene.elevators,
        door_fractions=door_fractions,
        cell_m=cell_m,
        robot_radius_m=robot_radius_m,
    )
