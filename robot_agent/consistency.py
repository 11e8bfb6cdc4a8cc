"""Free-space consistency of a pose: does the scan see through walls of the map?

ICP only checks that scan points lie near map points. Along a corridor a pose a metre or two
off can fit as well as the right one. What gives it away is the space the beams crossed: from
the right pose no beam passes through a mapped wall before its return; from a wrong one many
do. A person, a closed door or anything new in front of a wall shortens beams and so never
counts against the pose; only beams that go *through* map points do.

Beams are checked at a stride (about `beams` = 150 per scan), sampled every `step_m` from the sensor
up to `stop_short_m` before their return (at most `max_m`). A sample counts as a crossing when
the map point stored in its cell is within `wall_m` and faces the beam (``|n . d| > facing``),
so that a beam grazing a wall towards its own return is not a crossing.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from robot_agent.nearest import NearestPointGrid

__all__ = ["see_through_fraction"]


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
    a mapped wall when the sensor is at ``(rot, trans)`` (``e^{i theta}``, ``x + iy``)."""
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
