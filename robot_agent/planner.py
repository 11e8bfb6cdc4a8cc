"""Paths on a floor's occupancy grid: A* from a pose to a goal, pruned to waypoints.

`plan_path` searches the inflated grid (`robot_agent.grid`) 8-connected (a diagonal step only
where both cells beside it are free, so a path never squeezes between two corners), with the
octile heuristic, which never overestimates as no step costs less than its length. A step into
a cell of clearance ``c`` costs its length times ``1 + near_wall_weight * k(c)^2``, ``k`` going
from 1 at the inflated boundary to 0 at ``soft_clearance_m`` beyond it, so paths keep to the
middle of corridors and doors. The cell path is then pruned by line of sight: a waypoint is
dropped when the straight line that replaces it crosses no blocked cell and costs no more (by
the same cost of nearness) than the cells it replaces: shortcuts do not undo the wall cost.
The path starts at the start position and ends at the goal position with the goal's heading.

A* and the pruning run in compiled loops (numba, cached as `robot_agent.numba_cache` says):
a 30 x 14 m floor at 0.05 m (186,000 cells) plans in a few milliseconds (``bench/nav.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from robot_agent.errors import PlanningError
from robot_agent.grid import OccupancyGrid
from robot_agent.numba_cache import cache_kernels
from robot_agent.se2 import wrap_angle

__all__ = ["Path", "PlannerSettings", "plan_path"]

FloatArray = NDArray[np.float64]
cache_kernels()  # before the @njit(cache=True) below


@dataclass(frozen=True)
class Path:
    """Waypoints ``(K >= 2, 2)`` (map frame) driven in order, then ``goal_heading`` (rad)."""

    waypoints: FloatArray
    goal_heading: float

    def __post_init__(self) -> None:
        waypoints = np.asarray(self.waypoints, dtype=np.float64)
        if waypoints.ndim != 2 or waypoints.shape[1] != 2 or waypoints.shape[0] < 2:
            raise ValueError(f"waypoints must have shape (K>=2, 2), got {waypoints.shape}")
        if not (np.isfinite(waypoints).all() and math.isfinite(self.goal_heading)):
            raise ValueError("waypoints and goal_heading must be finite")
        waypoints.setflags(write=False)
        object.__setattr__(self, "waypoints", waypoints)
        object.__setattr__(self, "goal_heading", float(wrap_angle(self.goal_heading)))

    @property
    def goal(self) -> FloatArray:
        """The goal pose ``(3,)``."""
        return np.array([*self.waypoints[-1], self.goal_heading])

    @property
    def length_m(self) -> float:
        return float(np.hypot(*np.diff(self.waypoints, axis=0).T).sum())


@dataclass(frozen=True)
class PlannerSettings:
    near_wall_weight: float = 4.0  # extra cost factor at the inflated boundary
    soft_clearance_m: float = 0.5  # beyond the inflated boundary, where the extra cost ends


def plan_path(
    grid: OccupancyGrid,
    start: FloatArray,
    goal: FloatArray,
    settings: PlannerSettings = PlannerSettings(),
) -> Path:
    """A path from `start` ``(2,)`` or ``(3,)`` to the `goal` pose ``(3,)`` (map frame).

    Raises `PlanningError` when the start or the goal is off the grid or blocked, or when no
    free way joins them.
    """
    start, goal = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
    if start.shape not in ((2,), (3,)) or goal.shape != (3,):
        raise ValueError(
            f"start must be (2,) or (3,) and goal (3,), got {start.shape} and {goal.shape}"
        )
    if not (np.isfinite(start).all() and np.isfinite(goal).all()):
        raise ValueError("start and goal must be finite")
    ends = np.stack((start[:2], goal[:2]))
    ij, inside = grid.cells(ends)
    blocked = grid.blocked[ij[:, 0], ij[:, 1]]
    for k, what in enumerate(("start", "goal")):
        x, y = ends[k]
        if not inside[k]:
            raise PlanningError(f"the {what} ({x:.2f}, {y:.2f}) is off the grid")
        if blocked[k]:
            raise PlanningError(
                f"the {what} ({x:.2f}, {y:.2f}) is in an obstacle: less than the robot's radius "
                f"({grid.robot_radius_m:.2f} m) from a wall"
            )
    inflated = grid.robot_radius_m + grid.cell_m / 2
    soft = inflated + settings.soft_clearance_m
    cells = _astar(
        grid.blocked,
        grid.clearance,
        int(ij[0, 0]) * grid.shape[1] + int(ij[0, 1]),
        int(ij[1, 0]) * grid.shape[1] + int(ij[1, 1]),
        inflated,
        soft,
        settings.near_wall_weight,
    )
    if cells.shape[0] == 0:
        raise PlanningError(
            f"no path from ({start[0]:.2f}, {start[1]:.2f}) to ({goal[0]:.2f}, {goal[1]:.2f}): "
            "no free way joins them"
        )
    ij_path = np.column_stack((cells // grid.shape[1], cells % grid.shape[1]))
    keep = _prune(ij_path, grid.blocked, grid.clearance, inflated, soft, settings.near_wall_weight)
    waypoints = grid.centres(ij_path[keep])
    waypoints[0], waypoints[-1] = start[:2], goal[:2]
    if waypoints.shape[0] == 1:  # start and goal in one cell
        waypoints = np.stack((start[:2], goal[:2]))
    return Path(waypoints, float(goal[2]))


@njit(cache=True)
def _astar(blocked, clearance, start, goal, inflated, soft, weight):  # type: ignore[no-untyped-def]
    """Cells (flat indices, start to goal) of the cheapest path; empty when there is none."""
    nx, ny = blocked.shape
    n = nx * ny
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    heap_f = np.empty(8 * n + 1)
    heap_v = np.empty(8 * n + 1, dtype=np.int64)
    size = 0
    gi, gj = goal // ny, goal % ny
    sqrt2 = math.sqrt(2.0)
    g[start] = 0.0
    heap_f[0], heap_v[0], size = 0.0, start, 1
    di = (1, -1, 0, 0, 1, 1, -1, -1)
    dj = (0, 0, 1, -1, 1, -1, 1, -1)
    while size > 0:
        node = heap_v[0]
        size -= 1  # pop: the last element sifts down from the root
        last_f, last_v = heap_f[size], heap_v[size]
        k = 0
        while True:
            c = 2 * k + 1
            if c >= size:
                break
            if c + 1 < size and heap_f[c + 1] < heap_f[c]:
                c += 1
            if heap_f[c] >= last_f:
                break
            heap_f[k], heap_v[k] = heap_f[c], heap_v[c]
            k = c
        heap_f[k], heap_v[k] = last_f, last_v
        if closed[node]:
            continue
        closed[node] = True
        if node == goal:
            break
        i, j = node // ny, node % ny
        for m in range(8):
            a, b = i + di[m], j + dj[m]
            if a < 0 or a >= nx or b < 0 or b >= ny or blocked[a, b]:
                continue
            if m >= 4 and (blocked[i + di[m], j] or blocked[i, j + dj[m]]):
                continue
            nb = a * ny + b
            if closed[nb]:
                continue
            step = (sqrt2 if m >= 4 else 1.0) * _factor(clearance[a, b], inflated, soft, weight)
            cost = g[node] + step
            if cost < g[nb]:
                g[nb] = cost
                parent[nb] = node
                ddi, ddj = abs(a - gi), abs(b - gj)
                h = max(ddi, ddj) + (sqrt2 - 1.0) * min(ddi, ddj)  # octile
                k = size  # push: sift up
                size += 1
                while k > 0:
                    p = (k - 1) // 2
                    if heap_f[p] <= cost + h:
                        break
                    heap_f[k], heap_v[k] = heap_f[p], heap_v[p]
                    k = p
                heap_f[k], heap_v[k] = cost + h, nb
    if not closed[goal]:
        return np.empty(0, dtype=np.int64)
    count = 1
    node = goal
    while node != start:
        node = parent[node]
        count += 1
    out = np.empty(count, dtype=np.int64)
    node = goal
    for k in range(count - 1, -1, -1):
        out[k] = node
        node = parent[node]
    return out


@njit(cache=True)
def _factor(clearance, inflated, soft, weight):  # type: ignore[no-untyped-def]
    """The cost per unit length of a cell of `clearance` (see the module's docstring)."""
    near = min(max((soft - clearance) / (soft - inflated), 0.0), 1.0)
    return 1.0 + weight * near * near


@njit(cache=True)
def _line_cost(a, b, blocked, clearance, inflated, soft, weight):  # type: ignore[no-untyped-def]
    """The cost of the straight line between the centres of cells a and b ``(2,)`` (samples
    every quarter cell), inf when it crosses a blocked cell."""
    di, dj = b[0] - a[0], b[1] - a[1]
    steps = int(4 * max(abs(di), abs(dj))) + 1
    piece = math.sqrt(di * di + dj * dj) / steps
    cost = 0.0
    for s in range(steps + 1):
        t = s / steps
        i = math.floor(a[0] + 0.5 + t * di)
        j = math.floor(a[1] + 0.5 + t * dj)
        if blocked[i, j]:
            return np.inf
        if s > 0:
            cost += piece * _factor(clearance[i, j], inflated, soft, weight)
    return cost


@njit(cache=True)
def _prune(cells, blocked, clearance, inflated, soft, weight):  # type: ignore[no-untyped-def]
    """Indices of the cells ``(P, 2)`` kept as waypoints: a run of cells is replaced by the
    straight line between its ends when that line is free and costs no more than the run."""
    n = cells.shape[0]
    keep = np.empty(n, dtype=np.int64)
    keep[0], count = 0, 1
    anchor, run = 0, 0.0
    k = 1
    while k < n:
        a, b = cells[k - 1], cells[k]
        step = math.sqrt(float((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2))
        run_next = run + step * _factor(clearance[b[0], b[1]], inflated, soft, weight)
        line = _line_cost(cells[anchor], b, blocked, clearance, inflated, soft, weight)
        # half a cell's worth of slack: the line's samples and the run's cells weigh the
        # cells at its ends a little differently
        if k - anchor <= 1 or line <= run_next + 0.5 * (1.0 + weight):
            run = run_next
            k += 1
        else:  # the line to cell k does not pay: the run ends at cell k - 1
            keep[count] = k - 1
            count += 1
            anchor, run = k - 1, 0.0
    keep[count] = n - 1
    return keep[: count + 1]
