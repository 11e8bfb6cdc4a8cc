"""A precomputed nearest-map-point grid: the fixed map's search structure, built once.

For a fixed 2D map, a dense grid over the map's bounding box (plus a margin) stores in every
cell the index of the map point nearest to the cell's centre (exact, by a k-d tree query of
every centre, done once). A query takes the stored points of the 2 x 2 cells whose centres
surround it and keeps the closest of the four: a scale, a floor, two gathers and an argmin per
scan point, no tree walk, O(1) per point, vectorised over the scan; it agrees with an exact
k-d tree search for 997 points in 1000 (measured on the example floor).

Cheaper single-candidate variants were measured against an exact search and rejected: the
point of the query's own cell (with or without a sub-cell dither) and the nearest occupied
cell of a distance transform both shift the ICP optimum by 3-5 cm along a corridor, where
only a few points constrain the pose, because their errors do not average out.

The grid also holds each map point's unit normal (principal axis of its neighbourhood), used
by the ICP to detect degenerate geometry (a corridor constrains nothing along itself), and the
map's free-space grid (`robot_agent.freespace`) for the see-through check.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from robot_agent.freespace import FreeSpaceGrid
from robot_agent.pointmap import PointMap

__all__ = ["NearestPointGrid", "build_nearest_grid", "map_normals"]

FloatArray = NDArray[np.float64]
# cells in a grid beyond which building it would take too much memory (~ 4 bytes a cell)
MAX_CELLS = 60_000_000
# where the sentinel point of cells beyond the margin lies: no gate reaches it
FAR_AWAY_M = 1e9


@dataclass(frozen=True)
class NearestPointGrid:
    """Nearest map point of every cell of a ``(nx, ny)`` grid, flattened row-major.

    ``points_c``: map points ``(K + 1,)`` as complex ``x + iy``, the last one the sentinel far
    away; ``normals``: ``(K + 1, 2)`` unit; ``nearest``: int32 ``(nx * ny,)`` index into them;
    ``origin``: ``(2,)`` corner of cell ``(0, 0)``; ``cell_m``: side of a cell; ``shape``:
    ``(nx, ny)``; ``free_space``: the map's free-space grid, when it has one.
    """

    points_c: NDArray[np.complex128]
    normals: FloatArray
    nearest: NDArray[np.int32]
    origin: FloatArray
    cell_m: float
    shape: tuple[int, int]
    free_space: FreeSpaceGrid | None = None
    origin_c: complex = field(init=False)
    neighbours: NDArray[np.intp] = field(init=False)  # flat offsets of a 2 x 2 block, (4,)
    corner_offset: complex = field(init=False)  # from x/cell to the 2 x 2 block's corner
    rows: NDArray[np.intp] = field(init=False)  # 0 .. 4095, to pick one candidate per row

    def __post_init__(self) -> None:
        object.__setattr__(self, "origin_c", complex(self.origin[0], self.origin[1]))
        neighbours = np.array([0, 1, self.shape[1], self.shape[1] + 1], dtype=np.intp)
        object.__setattr__(self, "neighbours", neighbours)
        object.__setattr__(self, "corner_offset", -self.origin_c / self.cell_m - (0.5 + 0.5j))
        object.__setattr__(self, "rows", np.arange(4096))

    def closest(
        self, points_c: NDArray[np.complex128]
    ) -> tuple[NDArray[np.int32], NDArray[np.complex128], FloatArray]:
        """The map point closest to each point ``(N,)`` given as ``x + iy``: its index ``(N,)``,
        the residual ``map point - point`` ``(N,)`` (complex) and the distance ``(N,)``.

        Checked among the stored points of the 2 x 2 cells whose centres surround the query
        (as close as an exact search for 997 points in 1000, measured on the example floor).
        A point off the grid lands on a wrong cell (``clip``), whose point is a real map point
        or the sentinel: either way farther than the margin, so never a match.
        The ICP does the same lookup compiled, fused with its sums (`robot_agent.icp_kernel`).
        """
        uv = (points_c * (1.0 / self.cell_m) + self.corner_offset).view(np.float64)
        ij = uv.astype(np.intp)
        corner = ij[0::2] * self.shape[1] + ij[1::2]  # (N,) lower-left of the 2 x 2 cells
        candidates = self.nearest.take(corner[:, None] + self.neighbours, mode="clip")  # (N, 4)
        residuals = self.points_c.take(candidates) - points_c[:, None]  # (N, 4)
        distances = np.abs(residuals)
        best = (self._rows(points_c.shape[0]), distances.argmin(axis=1))
        return candidates[best], residuals[best], distances[best]

    def _rows(self, n: int) -> NDArray[np.intp]:
        return self.rows[:n] if n <= self.rows.shape[0] else np.arange(n)

    def stored(self, points_c: NDArray[np.complex128]) -> NDArray[np.intp]:
        """Index ``(N,)`` of the map point stored in each point's own cell (no 2 x 2 check):
        a quick "what wall is here" for checks that need no exact nearest point."""
        uv = (points_c * (1.0 / self.cell_m) + self.corner_offset + (0.5 + 0.5j)).view(np.float64)
        ij = uv.astype(np.intp)
        return self.nearest.take(ij[0::2] * self.shape[1] + ij[1::2], mode="clip").astype(np.intp)

    def query(self, points_in_map: FloatArray) -> tuple[NDArray[np.int32], FloatArray]:
        """Index ``(N,)`` of the closest map point of points ``(N, 2)``, and the distance."""
        index, _, distance = self.closest(points_in_map[:, 0] + 1j * points_in_map[:, 1])
        return index, distance


def map_normals(points: FloatArray, neighbours: int = 32) -> FloatArray:
    """Unit normals ``(K, 2)``: the minor axis of each point's `neighbours` nearest points."""
    k = min(neighbours, points.shape[0])
    if k < 3:
        return np.tile([1.0, 0.0], (points.shape[0], 1))
    _, idx = cKDTree(points).query(points, k=k)
    local = points[idx] - points[idx].mean(axis=1, keepdims=True)  # (K, k, 2)
    covariance = np.einsum("kni,knj->kij", local, local)  # (K, 2, 2)
    _, vectors = np.linalg.eigh(covariance)  # ascending eigenvalues
    return vectors[:, :, 0]


def build_nearest_grid(
    point_map: PointMap, *, cell_m: float = 0.01, margin_m: float = 1.0
) -> NearestPointGrid:
    """The grid of `point_map` at `cell_m`, extended by `margin_m` on every side.

    Each cell stores the map point nearest to the cell's centre (exact, by a k-d tree query
    done once here); a cell farther than `margin_m` from every map point stores a sentinel
    point far away, so it never matches. The ICP gate must be smaller than `margin_m`.
    """
    points = point_map.points_in_map
    origin = points.min(axis=0) - margin_m
    extent = points.max(axis=0) + margin_m - origin
    nx, ny = (np.ceil(extent / cell_m).astype(int) + 1).tolist()
    if nx * ny > MAX_CELLS:
        low, high = np.percentile(points, [0.5, 99.5], axis=0)
        core = high - low
        raise ValueError(
            f"a {nx}x{ny} grid is too large: the map spans {extent[0] - 2 * margin_m:.0f} x "
            f"{extent[1] - 2 * margin_m:.0f} m, 99 % of its points {core[0]:.0f} x "
            f"{core[1]:.0f} m (far points: a laser's no-return value read as a range?); "
            f"else use a coarser cell than {cell_m} m"
        )
    tree = cKDTree(points)
    centres_y = origin[1] + (np.arange(ny) + 0.5) * cell_m
    nearest = np.empty(nx * ny, dtype=np.int32)
    rows = max(1, 1_000_000 // ny)  # query about a million cells at a time
    for x0 in range(0, nx, rows):  # loop over blocks of grid rows, not over points
        centres_x = origin[0] + (np.arange(x0, min(nx, x0 + rows)) + 0.5) * cell_m
        centres = np.stack(np.meshgrid(centres_x, centres_y, indexing="ij"), axis=-1)
        _, index = tree.query(centres.reshape(-1, 2), distance_upper_bound=margin_m, workers=-1)
        nearest[x0 * ny : x0 * ny + index.shape[0]] = index  # index K (no point) = sentinel
    sentinel = np.array([FAR_AWAY_M, FAR_AWAY_M])
    padded = np.concatenate((points, sentinel[None, :]))
    return NearestPointGrid(
        points_c=padded[:, 0] + 1j * padded[:, 1],
        normals=np.concatenate((map_normals(points), [[1.0, 0.0]])),
        nearest=nearest,
        origin=origin,
        cell_m=float(cell_m),
        shape=(nx, ny),
        free_space=point_map.free_space,
    )
