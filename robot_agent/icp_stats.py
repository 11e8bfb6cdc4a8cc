"""The compiled statistics of an ICP result's final pairs (`robot_agent.icp`): how many, how
far, and how well their map normals and lever arms constrain the pose.

Separate from `robot_agent.icp_kernel`: they run once per scan, after the iterations.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from robot_agent.icp_kernel import NO_MATCH
from robot_agent.nearest import NearestPointGrid
from robot_agent.numba_cache import cache_kernels

__all__ = ["active_statistics", "line_information"]

cache_kernels()  # before the @njit(cache=True) below: they cache in the user's folder


def active_statistics(
    grid: NearestPointGrid, index: NDArray[np.intp], distance: NDArray[np.float64]
) -> tuple[int, float, tuple[float, float, float]]:
    """Over the matched points of the ICP's `index_out` and `distance_out` ``(L,)``:
    their number, their mean distance (NaN for none) and the information matrix of their map
    normals, ``sum n n^T`` as ``(xx, xy, yy)``."""
    active, distance_sum, sxx, sxy, syy = _active_statistics(grid.normals, index, distance)
    mean = distance_sum / active if active else math.nan
    return active, mean, (sxx, sxy, syy)


def line_information(
    grid: NearestPointGrid,
    scan: NDArray[np.complex128],
    rot: complex,
    trans: complex,
    index: NDArray[np.intp],
) -> NDArray[np.float64]:
    """The point-to-line normal equations' matrix ``(3, 3)`` of the matched scan points
    ``(L,)`` at ``(rot, trans)``, in ``(x, y, theta)`` order: ``sum J_j^T J_j`` with ``J_j =
    (n_x, n_y, n . (i (p_j - t)))``, the information of one unit-variance line distance each."""
    h = np.zeros((3, 3))
    _line_information(scan, rot, trans, grid.normals, index, h)
    return h


@njit(cache=True, nogil=True)
def _line_information(scan, rot, trans, normals, index, h):  # pragma: no cover (compiled)
    for j in range(scan.shape[0]):
        k = index[j]
        if k != NO_MATCH:
            q = rot * scan[j]  # p_j - t
            row = (normals[k, 0], normals[k, 1], normals[k, 1] * q.real - normals[k, 0] * q.imag)
            for a in range(3):
                for b in range(3):
                    h[a, b] += row[a] * row[b]


@njit(cache=True, nogil=True)
def _active_statistics(normals, index, distance):  # pragma: no cover (compiled)
    active, distance_sum, sxx, sxy, syy = 0, 0.0, 0.0, 0.0, 0.0
    for j in range(index.shape[0]):
        k = index[j]
        if k != NO_MATCH:
            x, y = normals[k, 0], normals[k, 1]
            active += 1
            distance_sum += distance[j]
            sxx += x * x
            sxy += x * y
            syy += y * y
    return active, distance_sum, sxx, sxy, syy
