"""The free-space grid of a map built from scans: things some scans saw and later rays crossed
(a person, a door) are free space, so the see-through check accepts the true pose on a map of
raw scans and still refuses a corridor pose a few metres off."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from robot_agent.consistency import see_through_fraction
from robot_agent.freespace import free_space_grid
from robot_agent.icp import IcpConfig, LostReason, localise
from robot_agent.lidar_sim import simulate_scan
from robot_agent.nearest import NearestPointGrid, build_nearest_grid
from robot_agent.scan import UTM_30LX, points_in_sensor
from robot_agent.se2 import invert, transform_points, wrap_angle
from robot_agent.survey import FloorScene, survey_poses

# people about the corridor: in one survey scan of four, elsewhere in the others
PEOPLE = np.array([[6.0, 0.6, 0.25], [9.0, 2.3, 0.25], [13.5, 0.7, 0.25], [18.0, 2.2, 0.25]])


@pytest.fixture(scope="module")
def busy_grid(scene: FloorScene) -> NearestPointGrid:
    """A map of raw survey scans: the people are in one of four."""
    from robot_agent.pointmap import build_map

    rng = np.random.default_rng(5)
    poses = survey_poses(scene.geometry.survey_path, 0.25)
    doors = {e.elevator_id: 1.0 for e in scene.elevators}
    scans = []
    for k, pose in enumerate(poses):
        people = PEOPLE if k % 4 == 0 else None
        ranges = simulate_scan(
            scene.world, pose, UTM_30LX, door_fractions=doors, people=people, rng=rng
        )
        scans.append(points_in_sensor(ranges, UTM_30LX))
    return build_nearest_grid(build_map(scans, poses, resolution_m=0.02, source="busy"))


def _scan_c(scene: FloorScene, pose: np.ndarray, seed: int) -> np.ndarray:
    ranges = simulate_scan(
        scene.world, pose, UTM_30LX, door_fractions={"E1": 1.0}, rng=np.random.default_rng(seed)
    )
    return points_in_sensor(ranges, UTM_30LX)


def _fraction(grid: NearestPointGrid, points: np.ndarray, pose: np.ndarray) -> float:
    scan = np.ascontiguousarray(points).view(np.complex128)[:, 0]
    return see_through_fraction(grid, scan, np.exp(1j * pose[2]), complex(pose[0], pose[1]))


@pytest.mark.parametrize("truth", [[11.0, 1.5, 0.0], [16.0, 1.8, np.pi / 2], [7.5, 1.5, np.pi]])
def test_true_pose_accepted_on_a_map_with_transient_people(
    scene: FloorScene, busy_grid: NearestPointGrid, truth: list[float]
) -> None:
    pose = np.array(truth)
    points = _scan_c(scene, pose, seed=1)
    # the map's points of the people are in the beams' way: at the default limit, a check
    # on map points alone would refuse the true pose
    points_only = dataclasses.replace(busy_grid, free_space=None)
    assert _fraction(points_only, points, pose) > IcpConfig().max_see_through
    assert _fraction(busy_grid, points, pose) < 0.02  # the free-space grid cleared them
    result = localise(busy_grid, points, pose + np.array([0.08, -0.05, 0.03]))
    assert result.ok, result.lost_reason
    assert np.hypot(*(result.map_from_sensor[:2] - pose[:2])) < 0.03
    assert abs(wrap_angle(result.map_from_sensor[2] - pose[2])) < np.deg2rad(0.5)


@pytest.mark.parametrize("offset_m", [-3.0, -1.5, 1.5, 3.0])
def test_aliased_corridor_pose_refused_on_a_map_with_transient_people(
    scene: FloorScene, busy_grid: NearestPointGrid, offset_m: float
) -> None:
    """At E1, a guess 1.5 or 3 m along the corridor (3 m: the other elevator, E2) fits locally;
    the beams through the corridor's walls give it away."""
    truth = np.array([16.0, 1.8, np.pi / 2])
    points = _scan_c(scene, truth, seed=2)
    guess = truth + np.array([offset_m, 0.0, 0.0])
    assert _fraction(busy_grid, points, guess) > IcpConfig().max_see_through
    result = localise(busy_grid, points, guess)
    right = np.hypot(*(result.map_from_sensor[:2] - truth[:2])) < 0.05
    assert right or not result.ok, result
    if not right and result.lost_reason is not LostReason.DEGENERATE:
        assert result.lost_reason is LostReason.SEES_THROUGH_WALLS


def test_hits_and_misses_of_a_wall_and_a_transient() -> None:
    """One wall seen by every scan, a post seen by the first scan only: later rays cross the
    post's cell (misses), so only the wall is occupied."""
    wall = np.column_stack((np.full(101, 3.0), np.linspace(-2.5, 2.5, 101)))  # map frame
    post = np.array([[1.5, 0.02]])
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.3, 0.1], [0.0, -0.3, -0.1], [0.2, 0.0, 0.0]])
    scans = [transform_points(invert(p), wall) for p in poses]
    scans[0] = np.concatenate((scans[0], transform_points(invert(poses[0]), post)))
    grid = free_space_grid(scans, poses, cell_m=0.05)
    at = lambda x, y: grid.is_occupied(np.array([complex(x, y)]))[0]  # noqa: E731
    assert at(3.01, 0.0) and at(3.01, 1.0)
    assert not at(1.5, 0.02)  # hit once (min_hits = 2), crossed by the later rays
    assert not at(2.0, 0.0)  # free space
    assert not at(-5.0, 0.0)  # off the grid
    index, _ = grid.cells(np.array([complex(1.5, 0.02)]))
    assert grid.hits.reshape(-1)[index[0]] == 1
    assert grid.misses.reshape(-1)[index[0]] >= 3
