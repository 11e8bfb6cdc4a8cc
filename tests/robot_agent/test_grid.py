"""Occupancy grids: every wall and glass occupied, elevator cars reached through their door
openings (closed doors drawn on request), inflation by the robot's radius, maps of scans."""

from __future__ import annotations

import numpy as np
import pytest

from robot_agent.grid import OccupancyGrid, floor_grid, grid_from_map
from robot_agent.planner import plan_path
from robot_agent.pointmap import PointMap
from robot_agent.survey import FloorScene
from site_model import Site


def _segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance ``(N,)`` from points ``(N, 2)`` to the nearest segment ``(S, 2, 2)``."""
    a, b = segments[None, :, 0], segments[None, :, 1]
    ab = b - a
    t = np.clip(((points[:, None] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    return np.linalg.norm(points[:, None] - (a + t[..., None] * ab), axis=-1).min(axis=1)


@pytest.fixture(scope="module")
def grid(scene: FloorScene) -> OccupancyGrid:
    return floor_grid(scene)


def test_glass_is_an_obstacle(grid: OccupancyGrid, scene: FloorScene) -> None:
    glass = scene.geometry.glass  # office and LAB1 fronts on floor 1
    middles = glass.mean(axis=1)
    ij, inside = grid.cells(middles)
    assert inside.all() and grid.occupied[ij[:, 0], ij[:, 1]].all()
    # the laser's world has no glass; the grid does
    assert not np.isin(scene.world.walls, glass).all(axis=(1, 2)).any()


def test_every_free_cell_keeps_the_robot_off_every_wall(grid: OccupancyGrid, scene) -> None:
    rng = np.random.default_rng(0)
    free = grid.free_centres()
    sample = free[rng.choice(free.shape[0], 4000, replace=False)]
    walls = np.concatenate((scene.geometry.walls, scene.geometry.glass))
    assert _segment_distance(sample, walls).min() >= grid.robot_radius_m
    # and the cells just inside the inflation are within a cell of the radius
    edge = grid.centres(np.argwhere(grid.blocked & (grid.clearance > 0.25)))
    assert _segment_distance(edge, walls).max() < grid.robot_radius_m + 2 * grid.cell_m


def test_cars_are_reached_through_their_open_doors(grid: OccupancyGrid, scene) -> None:
    for elevator in scene.elevators:
        # the door's middle, the outside and inside waypoints are free; the jambs are not
        assert not grid.is_blocked(np.stack((elevator.door_centre, elevator.outside))).any()
        assert not grid.is_blocked(elevator.inside[None]).any()
        jamb = elevator.door_centre + elevator.lateral * elevator.door_width_m / 2
        assert grid.is_blocked(jamb[None]).all()
        path = plan_path(grid, elevator.outside, np.array([*elevator.inside, 0.0]))
        assert path.waypoints.shape[0] == 2  # straight in


def test_a_closed_door_closes_the_car(scene: FloorScene) -> None:
    grid = floor_grid(scene, door_fractions={"E1": 0.0, "E2": 1.0})
    e1, e2 = scene.elevator("E1"), scene.elevator("E2")
    assert grid.is_blocked(e1.door_centre[None]).all()
    assert not grid.is_blocked(e2.door_centre[None]).any()
    half_open = floor_grid(scene, door_fractions={"E1": 0.5})
    assert half_open.occupied.sum() > floor_grid(scene).occupied.sum()


def test_off_the_grid_is_blocked(grid: OccupancyGrid) -> None:
    far = grid.origin - 1.0
    assert grid.is_blocked(far[None]).all()
    assert grid.clearance_at(far[None])[0] == 0.0


def test_the_radius_is_a_setting(scene: FloorScene) -> None:
    small, large = floor_grid(scene, robot_radius_m=0.2), floor_grid(scene, robot_radius_m=0.4)
    assert small.blocked.sum() < large.blocked.sum()
    # a 0.8 m robot cannot pass the 0.9 m door (less the half cell of the walls' rasters)
    e1 = scene.elevator("E1")
    assert large.is_blocked(e1.door_centre[None]).all()


def test_bad_grids_are_refused() -> None:
    with pytest.raises(ValueError, match="cell_m must be > 0"):
        OccupancyGrid(np.zeros((3, 3), bool), np.zeros(2), cell_m=0.0)
    with pytest.raises(ValueError, match="2-d grid"):
        OccupancyGrid(np.zeros(3, bool), np.zeros(2))


def test_a_grid_from_a_map_of_scans(floor_map: PointMap, scene: FloorScene, site: Site) -> None:
    grid = grid_from_map(floor_map, elevators=scene.elevators)
    waypoints = site.floor("1").waypoints
    poses = np.array([[w.x, w.y] for w in waypoints.values()])
    assert not grid.is_blocked(poses).any()
    path = plan_path(grid, poses[list(waypoints).index("WP-OFFICE")], np.array([26.0, 5.5, 0]))
    assert path.length_m > 25.0
    # what no mapping ray reached (outside the building) is an obstacle
    assert grid.is_blocked(np.array([[10.0, 7.0]])).all()
    assert not floor_grid(scene).is_blocked(np.array([[10.0, 7.0]])).any()
