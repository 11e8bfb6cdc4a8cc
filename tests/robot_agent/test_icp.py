"""ICP localisation (paper eq. (3)): recovery of seeded perturbations, robustness to the door,
and refusal of degenerate geometry and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from robot_agent.errors import ScanError
from robot_agent.geometry import parse_geometry
from robot_agent.icp import IcpConfig, IcpMethod, IcpResult, LostReason, localise
from robot_agent.lidar_sim import World, simulate_scan
from robot_agent.nearest import NearestPointGrid, build_nearest_grid
from robot_agent.pointmap import build_map
from robot_agent.scan import UTM_30LX, points_in_sensor
from robot_agent.se2 import wrap_angle
from robot_agent.survey import FloorScene, survey_poses
from tests.robot_agent.conftest import WP_E1

# poses of the typical floor: at E1, at the office, in LAB1, in LAB2, in the corridor
POSES = [
    WP_E1,
    np.array([4.0, -2.5, np.pi / 2]),
    np.array([22.0, -2.5, 0.3]),
    np.array([26.0, 5.5, -np.pi / 2]),
    np.array([8.0, 1.2, 0.0]),
]


def _errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    return float(np.hypot(*(estimate[:2] - truth[:2]))), abs(
        float(wrap_angle(estimate[2] - truth[2]))
    )


def _scan(scene: FloorScene, pose: np.ndarray, rng: np.random.Generator, door: float = 1.0):
    ranges = simulate_scan(scene.world, pose, UTM_30LX, door_fractions={"E1": door}, rng=rng)
    return points_in_sensor(ranges, UTM_30LX)


@pytest.mark.parametrize("pose_index", range(len(POSES)))
def test_recovers_seeded_perturbations(
    scene: FloorScene, grid: NearestPointGrid, pose_index: int
) -> None:
    """From guesses up to 0.2 m and 5 degrees off, the pose comes back within 30 mm, 0.5 deg."""
    rng = np.random.default_rng(100 + pose_index)
    truth = POSES[pose_index]
    for _ in range(6):
        points = _scan(scene, truth, rng)
        offset = np.r_[rng.uniform(-0.2, 0.2, 2), np.deg2rad(rng.uniform(-5, 5))]
        result = localise(grid, points, truth + offset)
        assert result.ok, result.lost_reason
        assert result.converged
        position_m, heading_rad = _errors(result.map_from_sensor, truth)
        assert position_m < 0.03
        assert heading_rad < np.deg2rad(0.5)
        assert result.active_points > 0.6 * result.scan_points
        assert result.mean_inlier_distance_m < 0.05


def test_door_points_are_outliers_not_a_pose_shift(
    scene: FloorScene, grid: NearestPointGrid
) -> None:
    """Paper Section 4.1: at WP-E1, the door closing and opening moves the pose < 50 mm, 0.5 deg,
    and the open door gives more active points and a smaller inlier distance."""
    rng = np.random.default_rng(7)
    closed = localise(grid, _scan(scene, WP_E1, rng, door=0.0), WP_E1)
    opened = localise(grid, _scan(scene, WP_E1, rng, door=1.0), WP_E1)
    assert opened.active_points > closed.active_points
    assert opened.mean_inlier_distance_m < closed.mean_inlier_distance_m
    for fraction in np.linspace(0.0, 1.0, 11):
        result = localise(grid, _scan(scene, WP_E1, rng, door=fraction), WP_E1)
        assert result.ok, (fraction, result.lost_reason)
        position_m, heading_rad = _errors(result.map_from_sensor, WP_E1)
        assert position_m < 0.05, fraction
        assert heading_rad < np.deg2rad(0.5), fraction


def test_wrong_guess_is_not_a_confident_wrong_pose(
    scene: FloorScene, grid: NearestPointGrid
) -> None:
    """From far wrong guesses the result is either right or flagged, never a confident error."""
    rng = np.random.default_rng(11)
    offsets = [
        [3, 0, 0],
        [-3, 0, 0],
        [1.5, 0, 0],
        [-1.5, 0, 0],
        [2.5, 0, 0],
        [-2.5, 0, 0],
        [0, -4, 0],
        [0, 1, 0],
        [0, 0, 2.5],
        [0, 0, 0.4],
        [1, 1, 0.3],
        [6, 2, 1],
    ]
    flagged = set()
    for truth in [*POSES, np.array([20.0, 1.5, 0.5])]:
        for door in (0.0, 1.0):
            points = _scan(scene, truth, rng, door=door)
            for offset in offsets:
                result = localise(grid, points, truth + np.array(offset, dtype=float))
                position_m, heading_rad = _errors(result.map_from_sensor, truth)
                right = position_m < 0.05 and heading_rad < 0.01
                if result.ok and result.degenerate:  # prior kept along the weak direction only
                    right = _prior_kept(result, truth, truth + np.array(offset, dtype=float))
                assert not result.ok or right, (truth, door, offset, result)
                if not result.ok and not right:
                    flagged.add(result.lost_reason)
    # corridor aliasing (a pose 1.4 m or 3 m off fits locally) is caught by the free space
    assert LostReason.SEES_THROUGH_WALLS in flagged


def _prior_kept(result: IcpResult, truth: np.ndarray, guess: np.ndarray) -> bool:
    """A degenerate result is right across its weak direction and in heading, and along it
    stays with the prior (the guess), as its covariance says (not a confident other pose)."""
    u = result.weak_direction
    error, prior = result.map_from_sensor[:2] - truth[:2], guess[:2] - truth[:2]
    across = abs(error @ np.array([-u[1], u[0]]))
    heading = abs(wrap_angle(result.map_from_sensor[2] - truth[2]))
    along_sigma = float(np.sqrt(u @ result.covariance[:2, :2] @ u))
    return across < 0.05 and heading < 0.01 and abs((error - prior) @ u) < 3 * along_sigma


def _corridor_grid_and_scan() -> tuple[NearestPointGrid, np.ndarray, np.ndarray]:
    corridor = parse_geometry(
        {
            "format": "fleet-elevator-broker/geometry",
            "version": 1,
            "walls": [{"points": [[0, 0], [200, 0]]}, {"points": [[0, 3], [200, 3]]}],
            "survey_path": [[60, 1.5], [140, 1.5]],
        }
    )
    world = World(walls=corridor.walls)
    rng = np.random.default_rng(3)
    poses = survey_poses(corridor.survey_path, 0.5)
    scans = [points_in_sensor(simulate_scan(world, p, UTM_30LX, rng=rng), UTM_30LX) for p in poses]
    corridor_grid = build_nearest_grid(build_map(scans, poses, resolution_m=0.02), cell_m=0.02)
    truth = np.array([100.0, 1.5, 0.0])
    points = points_in_sensor(simulate_scan(world, truth, UTM_30LX, rng=rng), UTM_30LX)
    return corridor_grid, points, truth


def test_long_featureless_corridor_without_a_prior_is_degenerate() -> None:
    """200 m of parallel walls constrain nothing along the corridor: with no motion prior
    (as relocalisation's hypotheses) the scan is lost, 'degenerate', along x."""
    corridor_grid, points, truth = _corridor_grid_and_scan()
    guess = truth + np.array([0.3, 0.05, 0.02])
    result = localise(corridor_grid, points, guess, IcpConfig(prior_sigma_m=None))
    assert result.lost_reason is LostReason.DEGENERATE
    assert abs(result.weak_direction[0]) > 0.99  # the corridor's axis
    assert not result.ok
    old_rule = localise(corridor_grid, points, guess, IcpConfig(degenerate_is_lost=True))
    assert old_rule.lost_reason is LostReason.DEGENERATE


@pytest.mark.parametrize("seed", range(5))
def test_corridor_keeps_the_prior_along_and_fixes_the_pose_across(seed: int) -> None:
    """With the guess as a 10 cm motion prior, a corridor scan is tracked: ok, degenerate
    along x, x where the prior said (the walls say nothing there), y and heading from the
    walls, and a covariance whose standard deviation along x is about the prior's."""
    corridor_grid, points, truth = _corridor_grid_and_scan()
    rng = np.random.default_rng(40 + seed)
    guess = truth + np.r_[rng.normal(0, 0.1, 2), np.deg2rad(rng.normal(0, 2))]
    result = localise(corridor_grid, points, guess)
    assert result.ok, result.lost_reason
    assert result.degenerate
    assert abs(result.weak_direction[0]) > 0.99
    assert abs(result.map_from_sensor[0] - guess[0]) < 0.01  # the prior kept along
    assert abs(result.map_from_sensor[1] - truth[1]) < 0.01  # right across
    assert abs(wrap_angle(result.map_from_sensor[2] - truth[2])) < np.deg2rad(0.3)
    sigma = np.sqrt(np.diag(result.covariance))
    assert 0.05 < sigma[0] < 0.11  # along: the prior's 0.1 m
    assert sigma[1] < 0.02


def test_no_valid_points_is_lost_not_a_crash(grid: NearestPointGrid) -> None:
    beams = UTM_30LX.beams
    for ranges in (
        np.full(beams, np.nan),
        np.full(beams, np.inf),
        np.full(beams, UTM_30LX.range_max),  # all at maximum range: no return
        np.full(beams, 50.0),
        np.zeros(beams),  # below range_min
    ):
        result = localise(grid, points_in_sensor(ranges, UTM_30LX), WP_E1)
        assert result.lost_reason is LostReason.NO_VALID_POINTS
        assert not result.ok
    assert localise(grid, np.empty((0, 2)), WP_E1).lost_reason is LostReason.NO_VALID_POINTS


def test_nan_ranges_are_dropped(scene: FloorScene, grid: NearestPointGrid) -> None:
    rng = np.random.default_rng(5)
    ranges = simulate_scan(scene.world, WP_E1, UTM_30LX, door_fractions={"E1": 1.0}, rng=rng)
    ranges[::3] = np.nan
    ranges[1::7] = np.inf
    result = localise(
        grid, points_in_sensor(ranges, UTM_30LX), WP_E1 + np.array([0.05, -0.05, 0.02])
    )
    assert result.ok
    assert _errors(result.map_from_sensor, WP_E1)[0] < 0.03


def test_too_few_points_is_lost(scene: FloorScene, grid: NearestPointGrid) -> None:
    rng = np.random.default_rng(6)
    points = _scan(scene, WP_E1, rng)[:25]
    assert localise(grid, points, WP_E1).lost_reason is LostReason.TOO_FEW_MATCHES


def test_scan_far_from_any_map_point_is_lost(grid: NearestPointGrid) -> None:
    points = np.column_stack((np.linspace(-1, 1, 500), np.full(500, 2.0)))
    result = localise(grid, points, np.array([500.0, 500.0, 0.0]))
    assert not result.ok
    assert result.lost_reason is LostReason.TOO_FEW_MATCHES


def test_iteration_budget_exhausted_is_not_converged(
    scene: FloorScene, grid: NearestPointGrid
) -> None:
    points = _scan(scene, WP_E1, np.random.default_rng(8))
    result = localise(
        grid, points, WP_E1 + np.array([0.15, 0.1, 0.05]), IcpConfig(max_iterations=2)
    )
    assert result.iterations == 2
    assert result.lost_reason is LostReason.NOT_CONVERGED


@pytest.mark.parametrize(
    ("points", "guess"),
    [
        (np.zeros((10, 3)), WP_E1),
        (np.zeros(10), WP_E1),
        (np.zeros((10, 2)), np.array([0.0, np.nan, 0.0])),
        (np.zeros((10, 2)), np.zeros(2)),
    ],
)
def test_malformed_input_raises_scan_error(
    grid: NearestPointGrid, points: np.ndarray, guess: np.ndarray
) -> None:
    with pytest.raises(ScanError):
        localise(grid, points, guess)


def test_malformed_ranges_raise_scan_error() -> None:
    with pytest.raises(ScanError, match="1081 beams"):
        points_in_sensor(np.ones(100), UTM_30LX)
    with pytest.raises(ScanError, match="shape"):
        points_in_sensor(np.ones((2, 1081)), UTM_30LX)
    with pytest.raises(ScanError, match="not numbers"):
        points_in_sensor(["a"] * 1081, UTM_30LX)


def test_people_in_front_of_walls_do_not_look_like_a_wrong_pose(
    scene: FloorScene, grid: NearestPointGrid
) -> None:
    """People shorten beams, they never make beams cross walls: the pose stays trusted."""
    rng = np.random.default_rng(12)
    people = np.array([[16.3, 2.6, 0.2], [15.0, 1.0, 0.25], [17.5, 0.5, 0.2], [14.0, 2.2, 0.2]])
    ranges = simulate_scan(
        scene.world, WP_E1, UTM_30LX, door_fractions={"E1": 1.0}, people=people, rng=rng
    )
    result = localise(grid, points_in_sensor(ranges, UTM_30LX), WP_E1 + np.array([0.05, 0, 0]))
    assert result.ok, result.lost_reason
    assert _errors(result.map_from_sensor, WP_E1)[0] < 0.03
    assert result.active_points < result.scan_points  # the people are outliers


def test_point_to_line_against_point_to_point_on_seeded_perturbations(
    scene: FloorScene, grid: NearestPointGrid
) -> None:
    """The same scans from the same guesses (up to 0.2 m and 5 degrees off): both methods
    bring every pose back within 30 mm and 0.5 degrees, point-to-line (Gauss-Newton on the
    lines of the map's normals) in fewer iterations and no less accurately (median)."""
    rng = np.random.default_rng(31)
    errors: dict[IcpMethod, list[float]] = {m: [] for m in IcpMethod}
    iterations: dict[IcpMethod, list[int]] = {m: [] for m in IcpMethod}
    for truth in POSES:
        for _ in range(4):
            points = _scan(scene, truth, rng)
            guess = truth + np.r_[rng.uniform(-0.2, 0.2, 2), np.deg2rad(rng.uniform(-5, 5))]
            for method in IcpMethod:
                result = localise(grid, points, guess, IcpConfig(method=method))
                assert result.ok, (method, result.lost_reason)
                position_m, heading_rad = _errors(result.map_from_sensor, truth)
                assert position_m < 0.03 and heading_rad < np.deg2rad(0.5), method
                errors[method].append(position_m)
                iterations[method].append(result.iterations)
    line, point = IcpMethod.POINT_TO_LINE, IcpMethod.POINT_TO_POINT
    assert np.median(iterations[line]) < np.median(iterations[point])
    assert np.median(errors[line]) <= np.median(errors[point]) * 1.1
