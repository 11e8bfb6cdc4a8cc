"""A* on the inflated grid: paths through free cells only, kept off walls by their cost,
pruned to few waypoints, ending with the goal's heading; clear errors when there is none."""

from __future__ import annotations

import numpy as np
import pytest

from robot_agent.errors import PlanningError
from robot_agent.grid import OccupancyGrid, floor_grid
from robot_agent.planner import Path, PlannerSettings, plan_path
from robot_agent.survey import FloorScene, floor_scene
from site_model import Site


@pytest.fixture(scope="module")
def grid(scene: FloorScene) -> OccupancyGrid:
    return floor_grid(scene)


def _samples(path: Path, step_m: float = 0.01) -> np.ndarray:
    pieces = []
    for a, b in zip(path.waypoints[:-1], path.waypoints[1:], strict=True):
        n = max(2, int(np.ceil(np.hypot(*(b - a)) / step_m)))
        pieces.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    return np.concatenate(pieces)


def _waypoints(site: Site, floor: str) -> dict[str, np.ndarray]:
    return {k: np.array([w.x, w.y, w.theta]) for k, w in site.floor(floor).waypoints.items()}


@pytest.mark.parametrize("floor", ["0", "1"])
def test_paths_between_all_waypoints_stay_in_free_space(site: Site, floor: str) -> None:
    grid = floor_grid(floor_scene(site, floor))
    waypoints = _waypoints(site, floor)
    for start in waypoints.values():
        for goal in waypoints.values():
            path = plan_path(grid, start, goal)
            assert not grid.is_blocked(_samples(path)).any()
            assert np.allclose(path.waypoints[0], start[:2])
            assert np.allclose(path.goal, goal)
            straight = np.hypot(*(goal[:2] - start[:2]))
            assert path.length_m >= straight - 1e-9


def test_the_path_keeps_to_the_middle_of_the_corridor(grid: OccupancyGrid) -> None:
    start, goal = np.array([2.0, 0.55]), np.array([28.0, 0.55, 0.0])
    kept_off = plan_path(grid, start, goal)
    hugging = plan_path(grid, start, goal, PlannerSettings(near_wall_weight=0.0))
    # without the wall cost, the straight line along the wall; with it, out in the corridor
    assert np.median(grid.clearance_at(_samples(hugging))) < 0.6
    assert np.median(grid.clearance_at(_samples(kept_off))) > 0.8  # soft: 0.325 + 0.5 m
    assert kept_off.length_m < hugging.length_m + 2.5


def test_line_of_sight_pruning_leaves_few_waypoints(grid: OccupancyGrid) -> None:
    path = plan_path(grid, np.array([4.0, -2.5]), np.array([26.0, 5.5, -np.pi / 2]))
    assert 3 <= path.waypoints.shape[0] <= 8
    assert path.goal_heading == pytest.approx(-np.pi / 2)
    assert path.length_m < 30.0


def test_a_start_or_goal_in_an_obstacle_is_refused(grid: OccupancyGrid) -> None:
    free = np.array([16.0, 1.8, 0.0])
    with pytest.raises(PlanningError, match=r"the start \(2.00, 0.10\) is in an obstacle"):
        plan_path(grid, np.array([2.0, 0.1]), free)
    with pytest.raises(PlanningError, match=r"the goal \(14.00, 2.90\) is in an obstacle"):
        plan_path(grid, free, np.array([14.0, 2.9, 0.0]))
    with pytest.raises(PlanningError, match=r"the goal \(100.00, 1.00\) is off the grid"):
        plan_path(grid, free, np.array([100.0, 1.0, 0.0]))


def test_no_free_way_is_refused(grid: OccupancyGrid, scene: FloorScene) -> None:
    outside = np.array([10.0, 7.0, 0.0])  # free, but outside the building
    assert not grid.is_blocked(outside[None, :2]).any()
    with pytest.raises(PlanningError, match="no free way joins them"):
        plan_path(grid, np.array([16.0, 1.8]), outside)
    closed = floor_grid(scene, door_fractions={})  # every door closed
    with pytest.raises(PlanningError, match="no free way"):
        plan_path(closed, np.array([16.0, 1.8]), np.array([16.0, 3.75, 0.0]))


def test_bad_inputs_are_refused(grid: OccupancyGrid) -> None:
    with pytest.raises(ValueError, match="goal \\(3,\\)"):
        plan_path(grid, np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        plan_path(grid, np.array([np.nan, 1.0]), np.zeros(3))
    with pytest.raises(ValueError, match="K>=2"):
        Path(np.zeros((1, 2)), 0.0)


def test_a_goal_in_the_start_cell(grid: OccupancyGrid) -> None:
    path = plan_path(grid, np.array([16.0, 1.8]), np.array([16.01, 1.81, 1.0]))
    assert path.waypoints.shape == (2, 2) and path.goal_heading == 1.0
