"""The free space the mapping scans saw: hit and miss counts of their rays on a grid.

A map made of raw scans holds everything the laser ever saw: walls, but also people, open
doors, chairs and noise that were there in some scans and not in others. A point cloud cannot
tell them apart; the rays can. Every mapping ray counts a *hit* in the cell of its return and
a *miss* in every cell it crossed before it (up to `stop_short_m` from the return, so that a
wall's own noisy cells are not cleared by the rays that end on it), as the hit and miss
updates of Cartographer's probability grids and the occupancy grids AMCL reads. A cell is
**occupied** when it was hit at least `min_hits` times and in at least `min_hit_ratio` of the
rays that reached it (``hits >= min_hit_ratio * (hits + misses)``): a person seen in three
scans, where twenty later rays passed freely, is free space; a wall, hit by every ray that
reached it, stays occupied. A cell no ray reached is unknown, which is not occupied.

The localiser's see-through check (`robot_agent.consistency`) asks whether a beam of the
scan passes through occupied cells before its return. Counts saturate at 65535 (uint16).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import distance_transform_edt

from robot_agent.se2 import transform_points

__all__ = ["FreeSpaceGrid", "free_space_grid"]

FloatArray = NDArray[np.float64]
COUNT_MAX = np.iinfo(np.uint16).max
SAMPLES_PER_BATCH = 4_000_000  # ray samples held at once while counting


@dataclass(frozen=True)
class FreeSpaceGrid:
    """Hit and miss counts ``(nx, ny)`` (uint16) of cells of side `cell_m` from `origin`
    ``(2,)`` (the corner of cell ``(0, 0)``, map frame), and the occupancy rule's parameters.

    ``occupied``: bool ``(nx * ny,)``, row-major, derived from the counts; ``clearance``:
    float32 ``(nx * ny,)``, the distance (m) from each cell's centre to the nearest occupied
    cell's (a beam's march skips that far at once, less 1.5 cells)."""

    hits: NDArray[np.uint16]
    misses: NDArray[np.uint16]
    origin: FloatArray
    cell_m: float
    min_hits: int = 2
    min_hit_ratio: float = 0.5
    occupied: NDArray[np.bool_] = field(init=False, repr=False)
    clearance: NDArray[np.float32] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        hits = self.hits.astype(np.float64)
        total = hits + self.misses
        occupied = (hits >= self.min_hits) & (hits >= self.min_hit_ratio * total)
        object.__setattr__(self, "occupied", occupied.reshape(-1))
        if occupied.any():
            clearance = distance_transform_edt(~occupied) * self.cell_m
        else:
            clearance = np.full(occupied.shape, np.inf)
        object.__setattr__(self, "clearance", clearance.astype(np.float32).reshape(-1))

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.hits.shape[0]), int(self.hits.shape[1])

    def cells(self, points_c: NDArray[np.complex128]) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
        """Flat cell index ``(N,)`` of points ``x + iy`` ``(N,)`` and whether it is on the grid."""
        uv = ((points_c - complex(self.origin[0], self.origin[1])) / self.cell_m).view(np.float64)
        i, j = np.floor(uv[0::2]).astype(np.intp), np.floor(uv[1::2]).astype(np.intp)
        nx, ny = self.shape
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        return np.where(inside, i * ny + j, 0), inside

    def is_occupied(self, points_c: NDArray[np.complex128]) -> NDArray[np.bool_]:
        """Whether each point ``x + iy`` ``(N,)`` lies in an occupied cell (off the grid: no)."""
        index, inside = self.cells(points_c)
        return self.occupied.take(index) & inside


def free_space_grid(
    scans_in_sensor: Sequence[FloatArray],
    map_from_sensor: FloatArray,
    *,
    cell_m: float = 0.05,
    stop_short_m: float = 0.1,
    margin_m: float = 1.0,
) -> FreeSpaceGrid:
    """Count the hits and misses of the rays of P scans ``(M_p, 2)`` (sensor frame) taken at
    poses ``(P, 3)`` (map frame): the rays go from each pose's position to each return."""
    poses = np.asarray(map_from_sensor, dtype=np.float64).reshape(-1, 3)
    ends = [transform_points(p, s) for p, s in zip(poses, scans_in_sensor, strict=True)]
    # a ray that meets a surface at a grazing angle runs along it for a while before its
    # return: its misses stop short by the band of the surface's cells over sin(incidence)
    stop = np.concatenate([_stop_short(s, stop_short_m, cell_m) for s in scans_in_sensor])
    counts = np.array([e.shape[0] for e in ends])
    if counts.sum() == 0:
        raise ValueError("no returns in the scans: no free space to count")
    end = np.concatenate(ends)  # (R, 2) returns, map frame
    start = np.repeat(poses[:, :2], counts, axis=0)  # (R, 2) sensor positions
    low = np.minimum(end.min(axis=0), poses[:, :2].min(axis=0)) - margin_m
    high = np.maximum(end.max(axis=0), poses[:, :2].max(axis=0)) + margin_m
    origin = np.floor(low / cell_m) * cell_m
    nx, ny = (np.ceil((high - origin) / cell_m).astype(int)).tolist()
    hits = np.zeros(nx * ny, dtype=np.int64)
    misses = np.zeros(nx * ny, dtype=np.int64)

    def flat(points: FloatArray) -> NDArray[np.intp]:
        ij = np.floor((points - origin) / cell_m).astype(np.intp)
        return ij[:, 0] * ny + ij[:, 1]

    hits += np.bincount(flat(end), minlength=nx * ny)
    length = np.hypot(*(end - start).T)  # (R,)
    step = cell_m / 2  # two samples a cell: no cell a ray crosses is skipped but by a corner
    samples = np.maximum(0, np.ceil((length - stop) / step).astype(np.intp))  # (R,)
    batch_ends = np.searchsorted(
        np.cumsum(samples), np.arange(1, 1 + samples.sum() // SAMPLES_PER_BATCH) * SAMPLES_PER_BATCH
    )
    for rays in np.split(np.arange(end.shape[0]), batch_ends):  # loop over batches of rays
        n = samples[rays]
        ray = np.repeat(rays, n)  # (S,) the ray of each sample
        k = np.arange(ray.shape[0]) - np.repeat(np.cumsum(n) - n, n)  # (S,) its rank on the ray
        t = (k * step / np.maximum(length[ray], 1e-12))[:, None]
        cell = flat(start[ray] + t * (end[ray] - start[ray]))
        first = np.ones(cell.shape[0], dtype=bool)  # count each cell once per ray
        first[1:] = (cell[1:] != cell[:-1]) | (ray[1:] != ray[:-1])
        misses += np.bincount(cell[first], minlength=nx * ny)
    return FreeSpaceGrid(
        hits=np.minimum(hits, COUNT_MAX).astype(np.uint16).reshape(nx, ny),
        misses=np.minimum(misses, COUNT_MAX).astype(np.uint16).reshape(nx, ny),
        origin=origin,
        cell_m=float(cell_m),
    )


def _stop_short(scan: FloatArray, stop_short_m: float, cell_m: float) -> FloatArray:
    """Per return of a scan ``(M, 2)`` (sensor frame, in beam order): how far short of it its
    ray's misses stop, ``(M,)``: `stop_short_m` plus 1.5 cells over the sine of the angle
    between the ray and the surface (the line through the neighbouring returns, when they are
    within 0.3 m; else the surface is taken as facing the ray), at most 1 m."""
    sine = np.ones(scan.shape[0])
    if scan.shape[0] >= 3:
        tangent = scan[2:] - scan[:-2]  # (M-2, 2) through the neighbours
        span = np.hypot(*tangent.T)
        ray = scan[1:-1]
        cross = np.abs(ray[:, 0] * tangent[:, 1] - ray[:, 1] * tangent[:, 0])
        with np.errstate(invalid="ignore", divide="ignore"):
            local = cross / (span * np.hypot(*ray.T))
        sine[1:-1] = np.where((span > 0) & (span < 0.3), local, 1.0)
    return np.minimum(stop_short_m + 1.5 * cell_m / np.maximum(sine, 1e-3), 1.0)
