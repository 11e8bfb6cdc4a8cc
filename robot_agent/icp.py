"""Point-to-point ICP of a scan against the floor map (paper Section 2.2, equation (3)).

`localise` matches the scan points ``d_j`` (sensor frame) to the map points ``r_i`` and finds
the pose ``(R, t)`` minimising ``E(R, t) = sum_ij w_ij |r_i - (R d_j + t)|^2``, where
``w_ij = 1`` when ``r_i`` is the map point closest to ``R d_j + t`` and closer than the
correspondence gate, else 0 (an outlier: a closed door, a person, anything not in the map).

Points are handled as complex numbers ``x + iy``: a rotation is a product by ``e^{i theta}``,
and the 2D Kabsch solution is the argument of one complex dot product, so one iteration is one
compiled pass over the scan points that matches them and sums the pairs
(`robot_agent.icp_kernel`), then a few complex scalar operations.

The result says when not to trust the pose (`LostReason`): no usable points, too few matches,
a jump away from the initial guess (divergence), no convergence, or beams that pass through
mapped walls (a fit that is locally good and globally wrong, such as a corridor pose a metre
or two off: `robot_agent.consistency`).

Degenerate geometry (the matched map normals leave a direction nearly unconstrained, as in a
long featureless corridor) is not being lost: the guess is the robot's motion prior, and
point-to-line ICP adds its information to the normal equations (a MAP update, as LOAM's
degeneracy-aware solution and Cartographer's scan matcher weigh the prediction), so along the
corridor the pose stays where the prior and the few constraining lines agree and across it the
walls fix it. The result is then ``ok`` with ``degenerate`` set, the weak direction, and a
covariance that carries the prior's variance along it. Without a prior (`prior_sigma_m` None,
as relocalisation's hypotheses, which are not priors) degenerate is lost, as before.
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from robot_agent.consistency import see_through_fraction
from robot_agent.elevator_geometry import Rectangles
from robot_agent.errors import ScanError
from robot_agent.icp_kernel import NO_MATCH, iterate
from robot_agent.icp_stats import pair_statistics
from robot_agent.nearest import NearestPointGrid
from robot_agent.se2 import transform_points

__all__ = ["IcpConfig", "IcpMethod", "IcpResult", "LostReason", "describe_checks", "localise"]

FloatArray = NDArray[np.float64]


class LostReason(StrEnum):
    NO_VALID_POINTS = "no_valid_points"
    TOO_FEW_MATCHES = "too_few_matches"
    DIVERGED = "diverged"
    NOT_CONVERGED = "not_converged"
    DEGENERATE = "degenerate"
    SEES_THROUGH_WALLS = "sees_through_walls"  # beams cross mapped walls: a wrong fit


class IcpMethod(StrEnum):
    """The error ICP minimises: distances to the map points (equation (3)), or to the lines
    through them along the map's normals (Censi's PL-ICP, as in csm)."""

    POINT_TO_POINT = "point_to_point"
    POINT_TO_LINE = "point_to_line"


@dataclass(frozen=True)
class IcpConfig:
    method: IcpMethod = IcpMethod.POINT_TO_LINE
    line_damping: float = 1e-6  # point-to-line: of the normal equations' trace
    robust_m: float = 0.0  # point-to-line: Cauchy scale of the line distances (0: none)
    # the gate: a farther pair is an outlier (w_ij = 0); wide to capture, then tight to refine,
    # so that a door in motion near its jambs does not pull the pose (paper Figures 8-11)
    max_correspondence_m: float = 0.3
    final_correspondence_m: float = 0.1
    max_iterations: int = 100
    tolerance_m: float = 1e-4  # converged when a step moves less than this ...
    tolerance_rad: float = 1e-4  # ... and turns less than this
    min_active_points: int = 40
    min_active_fraction: float = 0.2  # of the scan's valid points
    max_jump_m: float = 1.0  # farther from the initial guess: diverged
    max_jump_rad: float = 0.5
    # effective number of points constraining the weakest translation direction
    min_weak_constraint: float = 15.0
    min_weak_fraction: float = 0.05  # ... and as a fraction of the active points
    max_extrapolation: float = 10.0  # cap of an accelerated step, in last steps
    # at most this fraction of the checked beams may cross a mapped wall (robot_agent.
    # consistency): an occupied cell of the map's free-space grid (measured on the Intel log:
    # 98 % of the scans at their ICP pose under 0.06, a pose 3 m off along a corridor 0.076),
    # or, for a map of points only, a map point (then at most `max_see_through_points`);
    # None skips the check
    max_see_through: float | None = 0.06
    max_see_through_points: float = 0.1
    # point-to-line: the guess as a motion prior of this standard deviation, used along a
    # degenerate direction only (None: no prior, degenerate is lost), weighed by the effective
    # standard deviation of one line distance: 0.2 m, the along-corridor scatter of ICP times
    # the root of its weak constraint on the Intel log (the pairs' errors are correlated)
    prior_sigma_m: float | None = 0.1
    line_sigma_m: float = 0.2
    degenerate_is_lost: bool = False  # True: the old rule, a degenerate scan is lost


@dataclass(frozen=True)
class IcpResult:
    """The outcome of one scan's localisation.

    ``map_from_sensor``: the pose ``(3,)`` (x, y, theta); meaningful only when `ok`.
    ``active_points``: scan points within the gate at that pose (the paper's active points).
    ``weak_direction``: ``(2,)`` unit vector of the least constrained translation.
    ``degenerate``: the weak constraint is under the limit; the pose along `weak_direction`
    is then mostly the prior's. ``information``: ``(3, 3)`` in (x, y, theta), ``(H + K) /
    line_sigma_m^2`` of the final pairs' normal equations ``H`` and, when degenerate, the
    prior's ``K`` along the weak direction; `covariance` is its inverse.
    """

    map_from_sensor: FloatArray
    scan_points: int
    active_points: int
    mean_inlier_distance_m: float
    iterations: int
    converged: bool
    weak_constraint: float
    weak_direction: FloatArray
    lost_reason: LostReason | None = None
    degenerate: bool = False
    information: FloatArray = field(default_factory=lambda: np.zeros((3, 3)), repr=False)

    @property
    def covariance(self) -> FloatArray:
        """``(3, 3)``, (x, y, theta): the inverse of `information` (infinite when singular)."""
        if np.linalg.cond(self.information) > 1e12:
            return np.full((3, 3), np.inf)
        return np.asarray(np.linalg.inv(self.information), dtype=np.float64)

    @property
    def ok(self) -> bool:
        return self.lost_reason is None


def localise(
    grid: NearestPointGrid,
    points_in_sensor: FloatArray,
    initial_map_from_sensor: FloatArray,
    config: IcpConfig = IcpConfig(),
    *,
    ignore: Sequence[Rectangles] = (),
) -> IcpResult:
    """Register scan points ``(L, 2)`` (sensor frame) to the map from a pose guess ``(3,)``.

    `ignore`: map areas whose points (placed by the guess) are left out, such as the door zone
    of the elevator the robot faces: a moving door then cannot pull the pose at all.
    Raises `ScanError` for malformed input (shapes, non-finite points or guess); a well formed
    scan that cannot be localised gives a result with `lost_reason` set.
    """
    points = np.asarray(points_in_sensor, dtype=np.float64)
    guess = np.asarray(initial_map_from_sensor, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ScanError(f"scan points must have shape (L, 2), got {points.shape}")
    if guess.shape != (3,) or not np.isfinite(guess).all():
        raise ScanError(f"the initial pose must be 3 finite numbers, got {guess}")
    if not np.isfinite(points).all():  # (the common all-finite scan skips the copy)
        points = points[np.isfinite(points).all(axis=1)]
    if ignore and points.shape[0]:
        placed = transform_points(guess, points)
        inside = np.any([zone.inside_any(placed) for zone in ignore], axis=0)
        points = points[~inside]
    scan = np.ascontiguousarray(points).view(np.complex128)[:, 0]
    if scan.shape[0] < 3:
        return _lost(guess, scan.shape[0], LostReason.NO_VALID_POINTS)

    # per scan point: its map point r_i (NO_MATCH when w_ij = 0) and the distance to it
    index = np.full(scan.shape[0], NO_MATCH, dtype=np.intp)
    distance = np.full(scan.shape[0], np.inf)
    # the iterations, compiled (`robot_agent.icp_kernel.iterate`): point-to-line, r_i closest
    # to R d_j + t within the gate and the Gauss-Newton step of sum w_ij (n_i . (r_i - (R'
    # (R d_j + t) + t')))^2 about t (PL-ICP); or point-to-point, the closed-form (Kabsch)
    # (R', t') = argmin sum w_ij |r_i - (R' (R d_j + t) + t')|^2. A step under the tolerance,
    # or a limit cycle of the pairs (points flipping between lines, PL-ICP's usual end, which
    # stops at the cycle's mean pose), narrows the gate to refine, then ends; steps in a
    # steady, shrinking direction are extrapolated to their limit (accelerated ICP, Besl &
    # McKay 1992, IV-D), as along a corridor, where they converge slowly.
    rot, trans, iteration, converged = iterate(
        grid,
        scan,
        cmath.exp(1j * float(guess[2])),  # R as e^{i theta}
        complex(guess[0], guess[1]),  # t
        index,
        distance,
        point_to_line=config.method is IcpMethod.POINT_TO_LINE,
        gates=(config.max_correspondence_m, config.final_correspondence_m),
        max_iterations=config.max_iterations,
        tolerance=(config.tolerance_m, config.tolerance_rad),
        max_extrapolation=config.max_extrapolation,
        damping=config.line_damping,
        robust_m=config.robust_m,
        prior=_prior_information(guess, config),
    )
    result = _assess(grid, scan, index, distance, rot, trans, guess, iteration, converged, config)
    if result.ok and config.max_see_through is not None:
        see_through = see_through_fraction(grid, scan, rot, trans)
        limit = config.max_see_through if grid.free_space else config.max_see_through_points
        if see_through > limit:
            return replace(result, lost_reason=LostReason.SEES_THROUGH_WALLS)
    return result


def describe_checks(grid: NearestPointGrid, config: IcpConfig = IcpConfig()) -> list[str]:
    """The checks `localise` applies with `config` on `grid`'s map, in words, for reports."""
    c = config
    see_through = "off"
    if c.max_see_through is not None and grid.free_space is not None:
        see_through = f"on, free-space grid, <= {c.max_see_through:.0%} of beams through walls"
    elif c.max_see_through is not None:
        see_through = f"on, map points only (no free-space grid), <= {c.max_see_through_points:.0%}"
    return [
        f"method: {c.method.value.replace('_', '-')}",
        f"matches: >= {c.min_active_points} and >= {c.min_active_fraction:.0%} of the points",
        f"jump from the guess: <= {c.max_jump_m} m and {c.max_jump_rad} rad",
        f"convergence: < {c.tolerance_m} m and {c.tolerance_rad} rad within "
        f"{c.max_iterations} iterations (gate {c.max_correspondence_m} then "
        f"{c.final_correspondence_m} m)",
        f"degeneracy: weak constraint >= {c.min_weak_constraint} and "
        f">= {c.min_weak_fraction:.0%} of the matches",
        f"see-through: {see_through}",
    ]


def _prior_information(guess: FloatArray, config: IcpConfig) -> tuple[complex, float, float, float]:
    """The kernel's prior ``(t_p, k, weak_min, weak_fraction)`` (`icp_kernel.iterate`)."""
    if config.prior_sigma_m is None or config.method is not IcpMethod.POINT_TO_LINE:
        return 0j, 0.0, 0.0, 0.0
    k = (config.line_sigma_m / config.prior_sigma_m) ** 2
    return complex(guess[0], guess[1]), k, config.min_weak_constraint, config.min_weak_fraction


def _information(h: FloatArray, config: IcpConfig, prior_along: FloatArray | None) -> FloatArray:
    """``(H + K) / line_sigma_m^2`` ``(3, 3)`` in (x, y, theta) (class `IcpResult`) of the
    pairs' `h` (`pair_statistics`), ``K`` the prior's information along `prior_along` ``(2,)``
    (the degenerate direction) if any."""
    information = h
    if prior_along is not None:
        k = _prior_information(np.zeros(3), config)[1]
        information[:2, :2] += k * np.outer(prior_along, prior_along)
    return information / config.line_sigma_m**2


def _assess(
    grid: NearestPointGrid,
    scan: NDArray[np.complex128],
    index: NDArray[np.intp],
    distance: FloatArray,
    rot: complex,
    trans: complex,
    guess: FloatArray,
    iterations: int,
    converged: bool,
    config: IcpConfig,
) -> IcpResult:
    """The checks that make a pose trustworthy, on the last iteration's correspondences."""
    active, mean_distance, h = pair_statistics(grid, scan, rot, trans, index, distance)
    sxx, sxy, syy = float(h[0, 0]), float(h[0, 1]), float(h[1, 1])  # sum n n^T
    # eigen-decomposition of the symmetric 2 x 2 information matrix sum n n^T, in closed form
    half_trace, root = (sxx + syy) / 2, math.hypot((sxx - syy) / 2, sxy)
    weak = half_trace - root
    angle = 0.5 * math.atan2(2 * sxy, sxx - syy) + math.pi / 2  # direction of the weak one
    estimate = np.array([trans.real, trans.imag, cmath.phase(rot)])
    jump_m = abs(trans - complex(guess[0], guess[1]))
    jump_rad = abs(cmath.phase(rot * cmath.exp(-1j * float(guess[2]))))

    scan_points = scan.shape[0]
    degenerate = weak < max(config.min_weak_constraint, config.min_weak_fraction * active)
    has_prior = config.prior_sigma_m is not None and config.method is IcpMethod.POINT_TO_LINE
    weak_direction = np.array([math.cos(angle), math.sin(angle)])
    reason: LostReason | None = None
    if active < max(config.min_active_points, config.min_active_fraction * scan_points):
        reason = LostReason.TOO_FEW_MATCHES
    elif jump_m > config.max_jump_m or jump_rad > config.max_jump_rad:
        reason = LostReason.DIVERGED
    elif not converged:
        reason = LostReason.NOT_CONVERGED
    elif degenerate and (config.degenerate_is_lost or not has_prior):
        reason = LostReason.DEGENERATE
    return IcpResult(
        map_from_sensor=estimate,
        scan_points=scan_points,
        active_points=active,
        mean_inlier_distance_m=mean_distance,
        iterations=iterations,
        converged=converged,
        weak_constraint=weak,
        weak_direction=weak_direction,
        lost_reason=reason,
        degenerate=degenerate,
        information=_information(h, config, weak_direction if has_prior and degenerate else None),
    )


def _lost(guess: FloatArray, scan_points: int, reason: LostReason) -> IcpResult:
    return IcpResult(
        map_from_sensor=guess.copy(),
        scan_points=scan_points,
        active_points=0,
        mean_inlier_distance_m=float("nan"),
        iterations=0,
        converged=False,
        weak_constraint=0.0,
        weak_direction=np.array([1.0, 0.0]),
        lost_reason=reason,
    )
