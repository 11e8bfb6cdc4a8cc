"""The compiled ICP (`robot_agent.icp`): the whole iteration loop, and its pass over the scan.

One iteration on a 180-point scan is about 2 us of arithmetic, but driven from Python it was
8 us: the call into the compiled pass (19 arguments to unbox), the step's complex scalars, the
cycle and convergence tests. `iterate` runs every iteration in one compiled call instead
(measured on the Intel log: 109 -> ~40 us for the ~13 iterations of a scan).

Each iteration is one pass over the scan points (`match_and_sum`, and the point-to-line pass
`_match_and_solve_pl`): for each point ``d_j`` it forms ``p_j = R d_j + t``, finds the
closest map point ``r_i`` among the 2 x 2 grid cells around it (as `NearestPointGrid.closest`
does), applies the gate (``w_ij``) and adds the pair to the sums from which the step follows
in closed form (2D Kabsch, `kabsch_step`; or the 3 x 3 point-to-line normal equations). Then
the loop takes the step, detects a limit cycle of the pairs, tests convergence, narrows the
gate, and extrapolates steady steps (accelerated ICP), as `robot_agent.icp` describes.

numba compiles these functions at their first call in a process (a few seconds) and caches
the machine code (``cache=True``) in the user's cache folder (`robot_agent.numba_cache`;
``NUMBA_CACHE_DIR`` overrides it), never in the checkout: later processes load it in a
fraction of a second. Nothing is compiled at import. The loop and every function it calls are
in this one file: numba's cache notices a change of the caller's file only.
"""

from __future__ import annotations

import cmath
import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

from robot_agent.nearest import NearestPointGrid
from robot_agent.numba_cache import cache_kernels

__all__ = ["MAX_CYCLE", "NO_MATCH", "InlierSums", "iterate", "kabsch_step", "match_and_sum"]

cache_kernels()  # before the @njit(cache=True) below: they cache in the user's folder
NO_MATCH = -1  # the index of a scan point with no map point within the gate (w_ij = 0)
MAX_CYCLE = 8  # the longest limit cycle of pair sets that ends the iterations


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


def iterate(
    grid: NearestPointGrid,
    scan: NDArray[np.complex128],
    rot: complex,
    trans: complex,
    index_out: NDArray[np.intp],
    distance_out: NDArray[np.float64],
    *,
    point_to_line: bool,
    gates: tuple[float, float],
    max_iterations: int,
    tolerance: tuple[float, float],
    max_extrapolation: float,
    damping: float,
    robust_m: float,
    prior: tuple[complex, float, float, float],
) -> tuple[complex, complex, int, bool]:
    """Register the scan ``(L,)`` (sensor frame, ``x + iy``) from the pose ``(rot, trans)``:
    iterate (match, step) with the wide gate until a step is under `tolerance` ``(m, rad)``
    or the pairs cycle, then with the tight one (`gates` ``(wide, tight)``), at most
    `max_iterations` in all. Returns the pose ``(rot, trans)``, the iterations and whether it
    converged; `index_out` and `distance_out` ``(L,)`` hold the last iteration's matches (as
    `match_and_sum` writes them). Point-to-line (`_match_and_solve_pl`) with `damping`,
    `robust_m` and `prior`, or point-to-point (Kabsch)."""
    return _iterate(
        scan, rot, trans, point_to_line, gates[0], gates[1], max_iterations, tolerance[0],
        tolerance[1], max_extrapolation, damping, robust_m, prior[0], prior[1], prior[2],
        prior[3], grid.points_c, grid.normals, grid.nearest, grid.shape[0], grid.shape[1],
        1.0 / grid.cell_m, grid.corner_offset, index_out, distance_out,
    )  # fmt: skip


def kabsch_step(sums: InlierSums) -> tuple[complex, complex]:
    """``(R', t') = argmin sum w_ij |r_i - (R' p_j + t')|^2`` in closed form (2D Kabsch), from
    the inlier sums of `match_and_sum`: ``R'`` is the argument of
    ``h = sum conj(p_j - p_mean) (q_j - q_mean)`` with ``q_j = p_j + r_j``, ``t' = q_mean -
    R' p_mean``."""
    return _kabsch(*sums)  # type: ignore[no-any-return]


@njit(cache=True, nogil=True)
def _iterate(
    scan, rot, trans, point_to_line, gate, final_gate, max_iterations, tol_m, tol_rad,
    max_extrapolation, damping, robust_m, prior_t, k_prior, weak_min, weak_fraction,
    points_c, normals, nearest, nx, ny, inv_cell, corner_offset, index_out, out_d,
):  # fmt: skip  # pragma: no cover (compiled; tested through localise)
    # the last poses (t, R), to detect a cycle: at most MAX_CYCLE - 1, the newest last
    visited_t = np.empty(MAX_CYCLE, np.complex128)
    visited_r = np.empty(MAX_CYCLE, np.complex128)
    visited = 0
    previous, previous_shift, previous_turn = False, 0j, 0.0  # last change, to extrapolate
    converged, iterations = False, 0
    for iteration in range(1, max_iterations + 1):
        iterations = iteration
        if point_to_line:
            pairs, turn, shift = _match_and_solve_pl(
                scan, rot, trans, gate, points_c, normals, nearest, nx, ny, inv_cell,
                corner_offset, index_out, out_d, damping, robust_m, prior_t, k_prior,
                weak_min, weak_fraction,
            )  # fmt: skip
            if pairs < 3:
                break
            step_rot = cmath.exp(1j * turn)
            step_trans = trans + shift - step_rot * trans  # R' t + t' = t + dt
        else:
            n, p, r, pp, pr = _match_and_sum(
                scan, rot, trans, gate, points_c, nearest, nx, ny, inv_cell, corner_offset,
                index_out, out_d,
            )  # fmt: skip
            if n < 3:
                break
            step_rot, step_trans = _kabsch(n, p, r, pp, pr)
        rot = step_rot * rot
        new_trans = step_rot * trans + step_trans
        shift, turn = new_trans - trans, cmath.phase(step_rot)
        trans = new_trans
        # back where it was 2 to MAX_CYCLE steps ago: a limit cycle between sets of pairs
        # (points flipping between lines, PL-ICP's usual end); stop at the cycle's mean pose
        cycle = _cycle_length(visited_t, visited_r, visited, trans, rot, tol_m, tol_rad)
        if cycle:
            trans, rot = _mean_pose(visited_t, visited_r, visited, cycle - 1, trans, rot)
        if visited == MAX_CYCLE - 1:  # drop the oldest
            visited_t[:-1], visited_r[:-1] = visited_t[1:].copy(), visited_r[1:].copy()
            visited -= 1
        visited_t[visited], visited_r[visited] = trans, rot
        visited += 1
        if cycle or (abs(shift) < tol_m and abs(turn) < tol_rad):
            if gate <= final_gate:
                converged = True
                break
            gate, previous, visited = final_gate, False, 0  # refine with the tight gate
            continue
        # accelerated ICP (Besl & McKay 1992, IV-D): steps in a steady direction that shrink
        # by a ratio rho converge geometrically (along a corridor, slowly): jump to the limit
        gain = 0.0
        if previous:
            gain = _extrapolation_gain(
                previous_shift, previous_turn, shift, turn, max_extrapolation
            )
        if gain > 0:
            trans += gain * shift
            rot *= cmath.exp(1j * gain * turn)
            previous = False
        else:
            previous, previous_shift, previous_turn = True, shift, turn
    return rot / abs(rot), trans, iterations, converged


@njit(cache=True, nogil=True)
def _kabsch(n, p_sum, r_sum, pp, pr):  # pragma: no cover (compiled)
    spread = pp - abs(p_sum) ** 2 / n  # sum |p_j - p_mean|^2
    h = spread + pr - p_sum.conjugate() * r_sum / n
    step_rot = h / abs(h) if h != 0 else 1.0 + 0j
    return step_rot, (p_sum + r_sum) / n - step_rot * p_sum / n


@njit(inline="always")
def _extrapolation_gain(a, a_rad, b, b_rad, limit):  # pragma: no cover (compiled)
    """``rho / (1 - rho)`` (capped at `limit`) when the change ``(b, b_rad)`` is nearly
    parallel to the previous one ``(a, a_rad)`` and shorter by ``rho``; else 0. Rotation
    counts as its arc at 1 m."""
    norm_a, norm_b = math.hypot(abs(a), a_rad), math.hypot(abs(b), b_rad)
    dot = a.real * b.real + a.imag * b.imag + a_rad * b_rad
    if norm_a == 0 or norm_b == 0 or dot < 0.95 * norm_a * norm_b:
        return 0.0
    rho = norm_b / norm_a
    return min(rho / (1.0 - rho), limit) if rho < 1.0 else 0.0


@njit(inline="always")
def _cycle_length(visited_t, visited_r, count, trans, rot, tol_m, tol_rad):  # pragma: no cover
    """The length k of a cycle (the pose ``(trans, rot)`` is back within the tolerances of the
    k-th last of the `count` visited poses), 0 for none."""
    for k in range(2, count + 1):
        if (
            abs(trans - visited_t[count - k]) < tol_m
            and abs(cmath.phase(rot / visited_r[count - k])) < tol_rad
        ):
            return k
    return 0


@njit(inline="always")
def _mean_pose(visited_t, visited_r, count, last, trans, rot):  # pragma: no cover (compiled)
    """The mean of the `last` of the `count` visited poses and ``(trans, rot)`` (headings
    relative to ``rot``)."""
    t_sum, turns = 0j, 0.0
    for k in range(count - last, count):
        t_sum += visited_t[k]
        turns += cmath.phase(visited_r[k] / rot)
    return (trans + t_sum) / (last + 1), rot * cmath.exp(1j * turns / (last + 1))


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
    """Point-to-line (Censi's PL-ICP, with the map's normals ``n_i`` as in csm): match as
    `match_and_sum` does (its arguments, and the map's `normals`), and solve the linearised
    step about the sensor position ``t``::

        (dtheta, dt) = argmin sum_j w_ij (n_i . (r_i - p_j - dtheta J (p_j - t) - dt))^2

    (``J`` the 90 degree rotation), the 3 x 3 normal equations damped by `damping` times their
    trace (a direction no line constrains, as along a corridor, then does not move). Returns
    the number of pairs, ``dtheta`` and ``dt`` (complex); the step is ``p -> t + dt +
    e^{i dtheta} (p - t)``.

    The prior ``prior_t, k_prior, weak_min, weak_fraction``: the motion prior's position
    ``prior_t`` and information ``k_prior`` (in units of one line pair's: ``sigma_line^2 /
    sigma_prior^2``), used only along a degenerate direction (LOAM's degeneracy-aware update,
    in information form): when the weak eigenvalue ``lambda`` of the pairs' translation block
    ``sum w n n^T`` is under ``max(weak_min, weak_fraction * pairs)``, ``k_prior (u . (t + dt
    - prior_t))^2`` is added along its eigenvector ``u``, so the step along the corridor is
    the MAP one between the prior and the few lines that constrain it (``lambda / (lambda +
    k_prior)`` of the lines' pull); the well-constrained directions are left to the lines.
    """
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
