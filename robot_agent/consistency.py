"""Free-space consistency of a pose: does the scan see through walls of the map?

ICP only checks that scan points lie near map points. Along a corridor a pose a metre or two
off can fit as well as the right one. What gives it away is the space the beams crossed: from
the right pose no beam passes through a wall before its return; from a wrong one many do. A
person, a closed door or anything new in front of a wall shortens beams and so never counts
against the pose; only beams that go *through* the map's walls do.

What a wall is depends on the map:

- **with a free-space grid** (`robot_agent.freespace`, every map built from scans): a cell the
  mapping scans' rays saw as occupied (hit, and not passed through by most rays that reached
  it). A person, a door or a chair that some scans saw and later rays crossed is free space,
  so a map of raw scans of a busy lab works as it is;
- **without** (a map of points only, such as a version-1 map file): any stored map point
  within `wall_m` of the beam, which is right only for a map of static structure.

Beams are checked at a stride (about `beams` = 150 per scan), sampled every half free-space
cell (every `step_m` without a grid) from the sensor up to `stop_short_m` before their return
(at most `max_m`); with a grid, a beam that meets its surface at a grazing angle stops
shorter (`_through_occupied`), as the mapping rays' misses do. A sample counts as a crossing
when it is in a wall and the map point nearest to it faces the beam (``|n . d| > facing``),
so that a beam grazing a wall towards its own return is not a crossing.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from robot_agent.freespace import FreeSpaceGrid
from robot_agent.nearest import NearestPointGrid
from robot_agent.numba_cache import cache_kernels

__all__ = ["see_through_fraction"]

cache_kernels()  # before the compiled functions below: they cache in the user's folder
GRAZING_BAND_M = 0.1  # with a free-space grid: how far a grazing beam's check stops short ...
MAX_STOP_SHORT_M = 1.0  # ... at most


def see_through_fraction(
    grid: NearestPointGrid,
    scan: NDArray[np.complex128],
    rot: complex,
    trans: complex,
    *,
    beams: int = 150,
    step_m: float = 0.1,
    stop_short_m: float = 0.15,
    max_m: float = 30.0,
    wall_m: float = 0.05,
    facing: float = 0.5,
) -> float:
    """Fraction of the checked beams of `scan` ``(L,)`` (sensor frame, ``x + iy``) that cross
    a wall of the map when the sensor is at ``(rot, trans)`` (``e^{i theta}``, ``x + iy``)."""
    if grid.free_space is not None:
        return _through_occupied(grid, grid.free_space, scan, rot, trans, beams=beams,
                                 stop_short_m=stop_short_m, max_m=max_m, facing=facing)  # fmt: skip
    checked = scan[:: max(1, scan.shape[0] // beams)]
    length = np.abs(checked)
    keep = length > stop_short_m + step_m
    checked, length = checked[keep], length[keep]
    if checked.shape[0] == 0:
        return 0.0
    unit = checked / length  # (B,) beam directions, sensor frame
    steps = np.arange(step_m, max_m, step_m)  # (S,)
    valid = steps[None, :] < np.minimum(length - stop_short_m, max_m)[:, None]  # (B, S)
    direction = np.broadcast_to((rot * unit)[:, None], valid.shape)[valid]  # map frame, (V,)
    samples = rot * (unit[:, None] * steps[None, :])[valid] + trans  # (V,)
    index = grid.stored(samples)
    near = np.abs(grid.points_c.take(index) - samples) < wall_m
    normals = grid.normals.take(index, axis=0)
    faces = np.abs(normals[:, 0] * direction.real + normals[:, 1] * direction.imag) > facing
    crossed = np.zeros(valid.shape, dtype=bool)
    crossed[valid] = near & faces
    return float(crossed.any(axis=1).mean())


def _through_occupied(
    grid: NearestPointGrid,
    free: FreeSpaceGrid,
    scan: NDArray[np.complex128],
    rot: complex,
    trans: complex,
    *,
    beams: int,
    stop_short_m: float,
    max_m: float,
    facing: float,
) -> float:
    """The free-space grid's check of `beams` of the scan ``(L,)``: the fraction through
    occupied cells. A beam that meets its surface at a grazing angle runs along it before
    its return, so its check stops short by `stop_short_m` plus `GRAZING_BAND_M` over the
    sine of its incidence (from the neighbouring returns, as `robot_agent.freespace` does
    when it counts the misses), at most `MAX_STOP_SHORT_M`."""
    if scan.shape[0] == 0:
        return 0.0
    crossed, checked = _count_crossings(
        scan,
        max(1, scan.shape[0] // beams),
        rot,
        trans,
        stop_short_m,
        GRAZING_BAND_M,
        MAX_STOP_SHORT_M,
        max_m,
        free.cell_m,
        free.occupied,
        free.clearance,
        complex(free.origin[0], free.origin[1]),
        free.shape[0],
        free.shape[1],
        grid.nearest,
        grid.normals,
        1.0 / grid.cell_m,
        grid.corner_offset + (0.5 + 0.5j),
        grid.shape[0],
        grid.shape[1],
        facing,
    )
    return crossed / checked if checked else 0.0


@njit(cache=True, nogil=True)
def _count_crossings(
    scan, stride, rot, trans, stop_short, band, max_stop, max_m, cell, occupied, clearance,
    origin, nx, ny, nearest, normals, inv_grid_cell, grid_offset, gx, gy, facing,
):  # fmt: skip  # pragma: no cover (compiled)
    """Of every `stride`-th beam of `scan` ``(L,)`` (sensor frame) long enough to check, how
    many have a sample in an occupied cell whose nearest map point faces them; and how many
    were checked. Samples every half cell from the sensor at ``(rot, trans)``, skipping at
    once what the grid's clearance says is free."""
    crossed, checked, last = 0, 0, scan.shape[0] - 1
    step, inv_cell = cell / 2, 1.0 / cell
    for j in range(0, scan.shape[0], stride):
        length = abs(scan[j])
        tangent = scan[min(j + 1, last)] - scan[max(j - 1, 0)]  # through the neighbours
        span = abs(tangent)
        sine = 1.0
        if 0.0 < span < 0.3 and length > 0.0:
            sine = max(abs((tangent * scan[j].conjugate()).imag) / (span * length), 1e-3)
        reach = length - min(stop_short + band / sine, max_stop)
        if reach <= cell:
            continue
        checked += 1
        reach = min(reach, max_m)
        d = rot * scan[j] / length  # map frame
        s = step
        while s < reach:
            p = trans + d * s
            uv = (p - origin) * inv_cell
            if not (0.0 <= uv.real < nx and 0.0 <= uv.imag < ny):
                s += step
                continue
            c = int(uv.real) * ny + int(uv.imag)
            if not occupied[c]:
                s += max(step, clearance[c] - 1.5 * cell)  # no occupied cell nearer than that
                continue
            s += step
            g = p * inv_grid_cell + grid_offset  # the nearest-point grid's own cell
            if 0.0 <= g.real < gx and 0.0 <= g.imag < gy:
                k = nearest[int(g.real) * gy + int(g.imag)]
                if abs(normals[k, 0] * d.real + normals[k, 1] * d.imag) <= facing:
                    continue  # grazing the wall it is heading to
            crossed += 1
            break
    return crossed, checked
