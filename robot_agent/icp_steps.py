"""The steps of `robot_agent.icp.localise` in closed form: the 2D Kabsch step, the
accelerated step's gain, and the detection of a limit cycle of correspondence sets.

Python complex scalars throughout: NumPy scalar arithmetic would cost more here.
"""

from __future__ import annotations

import cmath
import math

from robot_agent.icp_kernel import InlierSums

__all__ = ["MAX_CYCLE", "cycle_length", "extrapolation_gain", "kabsch_step", "mean_pose"]

MAX_CYCLE = 8  # the longest limit cycle of pair sets that ends the iterations


def kabsch_step(sums: InlierSums) -> tuple[complex, complex]:
    """``(R', t') = argmin sum w_ij |r_i - (R' p_j + t')|^2`` in closed form (2D Kabsch), from
    the inlier sums of `match_and_sum`: ``R'`` is the argument of
    ``h = sum conj(p_j - p_mean) (q_j - q_mean)`` with ``q_j = p_j + r_j``, ``t' = q_mean -
    R' p_mean``."""
    n, p_sum, r_sum = sums.n, sums.p, sums.r
    spread = sums.pp - abs(p_sum) ** 2 / n  # sum |p_j - p_mean|^2
    h = spread + sums.pr - p_sum.conjugate() * r_sum / n
    step_rot = h / abs(h) if h != 0 else 1.0 + 0j
    return step_rot, (p_sum + r_sum) / n - step_rot * p_sum / n


def extrapolation_gain(
    previous: tuple[complex, float] | None, change: tuple[complex, float], limit: float
) -> float:
    """``rho / (1 - rho)`` (capped) when two successive changes are nearly parallel and
    shrinking by ``rho``; 0 when they are not. Rotation counts as its arc at 1 m."""
    if previous is None:
        return 0.0
    (a, a_rad), (b, b_rad) = previous, change
    norm_a, norm_b = math.hypot(abs(a), a_rad), math.hypot(abs(b), b_rad)
    dot = a.real * b.real + a.imag * b.imag + a_rad * b_rad
    if norm_a == 0 or norm_b == 0 or dot < 0.95 * norm_a * norm_b:
        return 0.0
    rho = norm_b / norm_a
    return min(rho / (1.0 - rho), limit) if rho < 1.0 else 0.0


def cycle_length(
    visited: list[tuple[complex, complex]],
    trans: complex,
    rot: complex,
    tol_m: float,
    tol_rad: float,
) -> int:
    """The length k of a cycle (the pose ``(trans, rot)`` is back within `tol_m` and `tol_rad` of
    the k-th last of the `visited` poses), 0 for none."""
    for k in range(2, len(visited) + 1):
        t, r = visited[-k]
        if abs(trans - t) < tol_m and abs(cmath.phase(rot / r)) < tol_rad:
            return k
    return 0


def mean_pose(
    visited: list[tuple[complex, complex]], trans: complex, rot: complex
) -> tuple[complex, complex]:
    """The mean of `visited` poses and ``(trans, rot)`` (headings relative to ``rot``)."""
    turns = [cmath.phase(r / rot) for _, r in visited]
    mean_t = (trans + sum(t for t, _ in visited)) / (len(visited) + 1)
    return mean_t, rot * cmath.exp(1j * sum(turns) / (len(turns) + 1))
