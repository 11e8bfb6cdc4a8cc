"""The compiled ICP pass (robot_agent.icp_kernel) against a plain NumPy reference, on seeded
random maps and scans: the same matches, sums, step and statistics to rounding."""

from __future__ import annotations

import cmath

import numpy as np
import pytest

from robot_agent.icp_kernel import NO_MATCH, InlierSums, kabsch_step, match_and_sum
from robot_agent.icp_stats import pair_statistics
from robot_agent.nearest import NearestPointGrid, build_nearest_grid
from robot_agent.pointmap import PointMap

GATE_M = 0.3
SEEDS = range(6)


def _random_grid(rng: np.random.Generator) -> NearestPointGrid:
    """Walls of random segments in an 8 m x 6 m room, points every ~2 cm, 2 cm cells."""
    starts = rng.uniform((0, 0), (8, 6), (12, 2))
    ends = starts + rng.normal(scale=1.5, size=(12, 2))
    t = np.linspace(0, 1, 100)[:, None, None]
    points = (starts + t * (ends - starts)).reshape(-1, 2)
    points = points + rng.normal(scale=0.003, size=points.shape)
    return build_nearest_grid(PointMap(points), cell_m=0.02, margin_m=0.5)


def _random_scan(rng: np.random.Generator, grid: NearestPointGrid, rot: complex, trans: complex):
    """Scan points ``(L,)`` in the sensor frame: near map points, in free space, off the grid."""
    near = rng.choice(grid.points_c[:-1], 700) + rng.normal(scale=0.1, size=(700, 2)) @ [1, 1j]
    free = rng.uniform(-1, 9, 200) + 1j * rng.uniform(-1, 7, 200)
    off = rng.uniform(-50, 50, 50) + 1j * rng.uniform(-50, 50, 50) + 1000 * rng.choice([-1, 1])
    return (np.concatenate((near, free, off)) - trans) / rot  # R^-1 (x - t)


def _reference(grid: NearestPointGrid, scan, rot: complex, trans: complex, gate: float):
    """The NumPy ICP iteration the kernel replaces: matches (`NearestPointGrid.closest`) and
    the inlier sums."""
    scan_in_map = rot * scan + trans
    index, residual, distance = grid.closest(scan_in_map)
    inlier = distance < gate
    p, r = scan_in_map[inlier], residual[inlier]
    sums = InlierSums(
        p.shape[0], complex(p.sum()), complex(r.sum()), np.vdot(p, p).real, complex(np.vdot(p, r))
    )
    return sums, np.where(inlier, index, NO_MATCH), distance, inlier


def _pose(seed: int) -> tuple[complex, complex]:
    rng = np.random.default_rng(1000 + seed)
    return cmath.exp(1j * rng.uniform(-np.pi, np.pi)), complex(*rng.uniform(-5, 5, 2))


@pytest.mark.parametrize("seed", SEEDS)
def test_matches_and_sums_equal_the_numpy_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    grid = _random_grid(rng)
    rot, trans = _pose(seed)
    scan = _random_scan(rng, grid, rot, trans)
    # evaluate a little off the pose the scan was made at, as an ICP iteration does
    rot, trans = rot * cmath.exp(0.01j), trans + 0.02 - 0.01j
    expected, expected_index, expected_distance, inlier = _reference(grid, scan, rot, trans, GATE_M)
    index = np.empty(scan.shape[0], dtype=np.intp)
    distance = np.empty(scan.shape[0])
    sums = match_and_sum(grid, scan, rot, trans, GATE_M, index, distance)

    assert 400 < sums.n < scan.shape[0] - 100  # inliers and outliers both
    assert sums.n == expected.n
    np.testing.assert_array_equal(index, expected_index)
    np.testing.assert_allclose(distance[inlier], expected_distance[inlier], rtol=1e-12)
    assert (distance[~inlier] >= GATE_M).all()
    for got, want in zip(sums[1:], expected[1:], strict=True):
        assert abs(got - want) <= 1e-12 * max(1.0, abs(want))


@pytest.mark.parametrize("seed", SEEDS)
def test_step_from_the_sums_is_the_centred_kabsch_solution(seed: int) -> None:
    """The step `localise` takes from the kernel's sums is the textbook solution on the
    centred pairs: ``R' = arg sum conj(p_j - p_mean) (q_j - q_mean)``, ``t' = q_mean - R'
    p_mean``; and a known small motion of the matched points is recovered."""
    rng = np.random.default_rng(seed)
    grid = _random_grid(rng)
    rot, trans = _pose(seed)
    scan = _random_scan(rng, grid, rot, trans)
    rot, trans = rot * cmath.exp(0.01j), trans + 0.02 - 0.01j
    index = np.empty(scan.shape[0], dtype=np.intp)
    distance = np.empty(scan.shape[0])
    step_rot, step_trans = kabsch_step(
        match_and_sum(grid, scan, rot, trans, GATE_M, index, distance)
    )

    inlier = index != NO_MATCH
    p = (rot * scan + trans)[inlier]
    q = grid.points_c[index[inlier]]
    h = np.vdot(p - p.mean(), q - q.mean())
    want_rot = h / abs(h)
    assert abs(step_rot - want_rot) < 1e-12
    assert abs(step_trans - (q.mean() - want_rot * p.mean())) < 1e-9

    motion_rot, motion_trans = cmath.exp(0.03j), 0.05 - 0.02j
    moved = motion_rot * p + motion_trans
    sums = InlierSums(
        p.shape[0],
        complex(p.sum()),
        complex((moved - p).sum()),
        np.vdot(p, p).real,
        complex(np.vdot(p, moved - p)),
    )
    got_rot, got_trans = kabsch_step(sums)
    assert abs(got_rot - motion_rot) < 1e-12
    assert abs(got_trans - motion_trans) < 1e-9


@pytest.mark.parametrize("seed", SEEDS)
def test_pair_statistics_equal_numpy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    grid = _random_grid(rng)
    rot, trans = _pose(seed)
    scan = _random_scan(rng, grid, rot, trans)
    index = rng.integers(0, grid.points_c.shape[0] - 1, scan.shape[0])
    index[rng.random(scan.shape[0]) < 0.3] = NO_MATCH
    distance = rng.uniform(0, GATE_M, scan.shape[0])
    matched = index != NO_MATCH

    active, mean, h = pair_statistics(grid, scan, rot, trans, index, distance)

    n = grid.normals[index[matched]]
    lever = rot * scan[matched]  # p_j - t
    jacobian = np.column_stack((n, n[:, 1] * lever.real - n[:, 0] * lever.imag))
    assert active == np.count_nonzero(matched)
    assert mean == pytest.approx(distance[matched].mean(), rel=1e-12)
    np.testing.assert_allclose(h, jacobian.T @ jacobian, rtol=1e-12)
    nothing = np.full(scan.shape[0], NO_MATCH)
    active, mean, h = pair_statistics(grid, scan, rot, trans, nothing, distance)
    assert (active, np.isnan(mean), np.abs(h).max()) == (0, True, 0.0)
