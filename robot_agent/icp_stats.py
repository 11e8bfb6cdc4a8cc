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

__all__ = ["pair_statistics"]

cache_kernels()  # before the @njit(cache=True) below: they cache in the user's folder


def pair_statistics(
    grid: NearestPointGrid,
    scan: NDArray[np.complex128],
    rot: complex,
    trans: complex,
    index: NDArray[np.intp],
    distance: NDArray[np.float64],
) -> tuple[int, float, NDArray[np.float64]]:
    """Over the matched scan points ``(L,)`` at ``(rot, trans)`` (the ICP's `index_out` and
    `distance_out`, `robot_agent.icp_kernel.iterate`): their number, their mean distance (NaN
    for none) and the point-to-line normal equations' matrix ``(3, 3)`` in ``(x, y, theta)``
    order, ``sum J_j^T J_j`` with ``J_j = (n_x, n_y, n . (i (p_j - t)))``, the information of
    one unit-variance line distance each; its top-left ``2 x 2`` is ``sum n n^T`` of the
    matched map normals."""
    h = np.zeros((3, 3))
    active, distance_sum = _pair_statistics(scan, rot, grid.normals, index, distance, h)
    return active, distance_sum / active if active else math.nan, h


@njit(cache=True, nogil=True)
def _pair_statistics(scan, rot, normals, index, distance, h):  # pragma: no cover (compiled)
    active, distance_sum = 0, 0.0
    for j in range(scan.shape[0]):
        k = index[j]
        if k != NO_MATCH:
            active += 1
            distance_sum += distance[j]
            q = rot * scan[j]  # p_j - t
            row = (normals[k, 0], normals[k, 1], normals[k, 1] * q.real - normals[k, 0] * q.imag)
            for a in range(3):
                for b in range(3):
                    h[a, b] += row[a] * row[b]
    return active, distance_sum
