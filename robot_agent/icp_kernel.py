"""The compiled pass of one ICP iteration (`robot_agent.icp`): match every scan point, sum.

One point-to-point iteration on a 1081-point scan is a few microseconds of arithmetic, but as
NumPy array operations it was 25-35 calls on ``(L,)`` and ``(L, 4)`` temporaries (gathers,
abs, argmin, boolean indexing), ~80 us in all, the overhead of each call outweighing its work.
`match_and_sum` does the same in one compiled pass over the scan points, ~20 us: for each point
``d_j`` it forms ``p_j = R d_j + t``, finds the closest map point ``r_i`` among the 2 x 2 grid
cells around it (as `NearestPointGrid.closest` does), applies the gate (``w_ij``) and adds the
pair to the five sums from which the closed-form (2D Kabsch) step follows. Only the loop over
the points is compiled; the ICP itself stays in Python, in `robot_agent.icp.localise`.

numba compiles these functions at their first call in a process (about a second) and caches
the machine code (``cache=True``) in the user's cache folder (`robot_agent.numba_cache`;
``NUMBA_CACHE_DIR`` overrides it), never in the checkout: later processes load it in a
fraction of a second. Nothing is compiled at import.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from robot_agent.nearest import NearestPointGrid
from robot_agent.numba_cache import cache_kernels

__all__ = [
    "NO_MATCH",
    "InlierSums",
    "active_statistics",
    "line_information",
    "match_and_solve_pl",
    "match_and_sum",
]

cache_kernels()  # before the @njit(cache=True) below: they cache in the user's folder
NO_MATCH = -1  # the index of a scan point with no map point within the gate (w_ij = 0)


class InlierSums(NamedTuple):
    """Sums over the inliers ``j`` (``w_ij = 1``) of ``p_j = R d_j + t`` and of the residuals
    ``r_j = r_i - p_j``: ``n``, ``sum p_j``, ``sum r_j``, ``sum |p_j|^2``, ``sum conj(p_j) r_j``."""

    n: int
    p: complex
    r: complex
    pp: float
    pr: complex


def match_and_sum(
    grid: NearestPointGrid,
    scan: NDArray[np.complex128],
    rot: complex,
    trans: complex,
    gate: float,
    index_out: NDArray[np.intp],
    distance_out: NDArray[np.float64],
) -> InlierSums:
    """Match the scan points ``(L,)`` (sensor frame, ``x + iy``) placed by ``(rot, trans)``
    to their closest map points and sum over the pairs closer than `gate`.

    Writes, per scan point, the index of its map point (`NO_MATCH` beyond the gate) into
    `index_out` ``(L,)`` and the distance to it into `distance_out` ``(L,)`` (infinite for a
    point off the grid, whose map points are all farther than the grid's margin).
    """
    return InlierSums(
        *_match_and_sum(
            scan,
            rot,
            trans,
            gate,
            grid.points_c,
            grid.nearest,
            grid.shape[0],
            grid.shape[1],
            1.0 / grid.cell_m,
            grid.corner_offset,
            index_out,
            distance_out,
        )
    )


def match_and_solve_pl(
    grid: NearestPointGrid,
    scan: NDArray[np.complex128],
    rot: complex,
    trans: complex,
    gate: float,
    index_out: NDArray[np.intp],
    distance_out: NDArray[np.float64],
    damping: float,
    robust_m: float = 0.0,
    prior: tuple[complex, float, float, float] = (0j, 0.0, 0.0, 0.0),
) -> tuple[int, float, complex]:
    """Point-to-line (Censi's PL-ICP, with the map's normals ``n_i`` as in csm): match as
    `match_and_sum` does, and solve the linearised step about the sensor position ``t``::

        (dtheta, dt) = argmin sum_j w_ij (n_i . (r_i - p_j - dtheta J (p_j - t) - dt))^2

    (``J`` the 90 degree rotation), the 3 x 3 normal equations damped by `damping` times their
    trace (a direction no line constrains, as along a corridor, then does not move). Returns
    the number of pairs, ``dtheta`` and ``dt`` (complex); the step is ``p -> t + dt +
    e^{i dtheta} (p - t)``.

    `prior` ``(t_p, k, weak_min, weak_fraction)``: the motion prior's position ``t_p`` and
    information ``k`` (in units of one line pair's: ``sigma_line^2 / sigma_prior^2``), used
    only along a degenerate direction (LOAM's degeneracy-aware update, in information form):
    when the weak eigenvalue ``lambda`` of the pairs' translation block ``sum w n n^T`` is
    under ``max(weak_min, weak_fraction * pairs)``, ``k (u . (t + dt - t_p))^2`` is added
    along its eigenvector ``u``, so the step along the corridor is the MAP one between the
    prior and the few lines that constrain it (``lambda / (lambda + k)`` of the lines' pull);
    the well-constrained directions are left to the lines.
    """
    return _match_and_solve_pl(
        scan,
        rot,
        trans,
        gate,
        grid.points_c,
        grid.normals,
        grid.nearest,
        grid.shape[0],
        grid.shape[1],
        1.0 / grid.cell_m,
        grid.corner_offset,
        index_out,
        distance_out,
        damping,
        robust_m,
        prior[0],
        prior[1],
        prior[2],
        prior[3],
    )


def active_statistics(
    grid: NearestPointGrid, index: NDArray[np.intp], distance: NDArray[np.float64]
) -> tuple[int, float, tuple[float, float, float]]:
    """Over the matched points of `match_and_sum`'s `index_out` and `distance_out` ``(L,)``:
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
def _match_and_sum(
    scan, rot, trans, gate, points_c, nearest, nx, ny, inv_cell, corner_offset, index_out, out_d
):  # pragma: no cover (compiled; tested against the NumPy reference)
    # unsigned indices: numba guards each signed index against wrapping around, a few
    # instructions on every gather's critical path (a quarter of the pass); these are >= 0
    if nearest.itemsize != 4:
        raise TypeError("the grid's nearest-point indices must be int32")
    nearest_u, row, one = nearest.view(np.uint32), np.uint64(ny), np.uint64(1)
    n, p_sum, r_sum, pp, pr = 0, 0j, 0j, 0.0, 0j
    for j in range(scan.shape[0]):
        p = rot * scan[j] + trans  # R d_j + t
        uv = p * inv_cell + corner_offset  # lower-left of the 2 x 2 cells, in cells
        best, best_d2 = np.uint32(0), math.inf
        if 0.0 <= uv.real < nx - 1 and 0.0 <= uv.imag < ny - 1:  # else: off the grid
            corner = np.uint64(uv.real) * row + np.uint64(uv.imag)
            best, best_d2 = _closest_of(
                p,
                points_c,
                nearest_u[corner],
                nearest_u[corner + one],
                nearest_u[corner + row],
                nearest_u[corner + row + one],
            )
        distance = math.sqrt(best_d2)
        out_d[j] = distance
        if distance < gate:  # w_ij = 1
            r = points_c[best] - p  # r_i - (R d_j + t)
            index_out[j] = best
            n += 1
            p_sum += p
            r_sum += r
            pp += p.real * p.real + p.imag * p.imag
            pr += p.conjugate() * r
        else:
            index_out[j] = NO_MATCH
    return n, p_sum, r_sum, pp, pr


@njit(cache=True, nogil=True)
def _match_and_solve_pl(
    scan, rot, trans, gate, points_c, normals, nearest, nx, ny, inv_cell, corner_offset,
    index_out, out_d, damping, robust_m, prior_t, k_prior, weak_min, weak_fraction,
):  # fmt: skip  # pragma: no cover (compiled; tested against point-to-point on the same scans)
    if nearest.itemsize != 4:
        raise TypeError("the grid's nearest-point indices must be int32")
    nearest_u, row, one = nearest.view(np.uint32), np.uint64(ny), np.uint64(1)
    n = 0
    h00 = h01 = h02 = h11 = h12 = h22 = g0 = g1 = g2 = 0.0
    for j in range(scan.shape[0]):
        p = rot * scan[j] + trans  # R d_j + t
        uv = p * inv_cell + corner_offset
        best, best_d2 = np.uint32(0), math.inf
        if 0.0 <= uv.real < nx - 1 and 0.0 <= uv.imag < ny - 1:
            corner = np.uint64(uv.real) * row + np.uint64(uv.imag)
            best, best_d2 = _closest_of(
                p,
                points_c,
                nearest_u[corner],
                nearest_u[corner + one],
                nearest_u[corner + row],
                nearest_u[corner + row + one],
            )
        distance = math.sqrt(best_d2)
        out_d[j] = distance
        if distance < gate:  # w_ij = 1
            index_out[j] = best
            r = points_c[best] - p
            nx_, ny_ = normals[best, 0], normals[best, 1]
            q = p - trans  # lever arm about the sensor
            a0 = ny_ * q.real - nx_ * q.imag  # n . (J q)
            e = nx_ * r.real + ny_ * r.imag  # n . (r_i - p_j), the distance to the line
            n += 1
            w = 1.0
            if robust_m > 0.0:
                u = e / robust_m
                w = 1.0 / (1.0 + u * u)  # Cauchy
            wa0, wnx, wny = w * a0, w * nx_, w * ny_
            h00 += wa0 * a0
            h01 += wa0 * nx_
            h02 += wa0 * ny_
            h11 += wnx * nx_
            h12 += wnx * ny_
            h22 += wny * ny_
            g0 += wa0 * e
            g1 += wnx * e
            g2 += wny * e
        else:
            index_out[j] = NO_MATCH
    if n < 3:
        return n, 0.0, 0j
    lam = damping * (h00 + h11 + h22)
    if k_prior > 0.0:  # the prior along a degenerate direction u: k (u . (t + dt - t_p))^2
        half, root = (h11 + h22) / 2, math.hypot((h11 - h22) / 2, h12)
        if half - root < max(weak_min, weak_fraction * n):
            angle = 0.5 * math.atan2(2 * h12, h11 - h22) + math.pi / 2  # the weak direction
            ux, uy = math.cos(angle), math.sin(angle)
            pull = k_prior * (ux * (prior_t.real - trans.real) + uy * (prior_t.imag - trans.imag))
            h11 += k_prior * ux * ux
            h12 += k_prior * ux * uy
            h22 += k_prior * uy * uy
            g1 += pull * ux
            g2 += pull * uy
    h00 += lam
    h11 += lam
    h22 += lam
    # 3 x 3 symmetric solve by cofactors
    c00 = h11 * h22 - h12 * h12
    c01 = h02 * h12 - h01 * h22
    c02 = h01 * h12 - h02 * h11
    det = h00 * c00 + h01 * c01 + h02 * c02
    if det <= 0.0:
        return n, 0.0, 0j
    c11 = h00 * h22 - h02 * h02
    c12 = h01 * h02 - h00 * h12
    c22 = h00 * h11 - h01 * h01
    x0 = (c00 * g0 + c01 * g1 + c02 * g2) / det
    x1 = (c01 * g0 + c11 * g1 + c12 * g2) / det
    x2 = (c02 * g0 + c12 * g1 + c22 * g2) / det
    return n, x0, complex(x1, x2)


@njit(inline="always")
def _closest_of(p, points_c, k0, k1, k2, k3):  # pragma: no cover (compiled)
    """The closest of four map points to ``p`` and its squared distance, by a tournament of
    selects (no branch on the loaded data: a mispredicted one costs more than the comparison);
    a tie goes to the first, as ``argmin`` does."""
    d0, d1 = _squared_distance(points_c[k0], p), _squared_distance(points_c[k1], p)
    d2, d3 = _squared_distance(points_c[k2], p), _squared_distance(points_c[k3], p)
    k01, k23 = k1 if d1 < d0 else k0, k3 if d3 < d2 else k2
    d01, d23 = min(d0, d1), min(d2, d3)
    return (k23 if d23 < d01 else k01), min(d01, d23)


@njit(inline="always")
def _squared_distance(a, b):  # pragma: no cover (compiled)
    d = a - b
    return d.real * d.real + d.imag * d.imag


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
