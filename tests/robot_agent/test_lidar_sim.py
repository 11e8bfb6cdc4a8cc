"""The LIDAR simulator: exact ranges in known geometry, glass, people, doors, noise model."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from robot_agent.geometry import parse_geometry
from robot_agent.lidar_sim import World, cast_rays, door_fractions_from_truth, simulate_scan
from robot_agent.scan import UTM_30LX, points_in_sensor
from robot_agent.se2 import transform_points
from robot_agent.survey import FloorScene
from tests.robot_agent.conftest import WP_E1

QUIET = dataclasses.replace(UTM_30LX, sigma_near_m=0.0, sigma_far_m=0.0, dropout_probability=0.0)
BOX = parse_geometry(
    {
        "format": "fleet-elevator-broker/geometry",
        "version": 1,
        "walls": [
            {"points": [[-2, -1], [4, -1], [4, 3], [-2, 3], [-2, -1]]},
            {"kind": "glass", "points": [[1, -1], [1, 3]]},
        ],
    }
)


def test_ranges_in_a_box_are_exact() -> None:
    world = World(walls=BOX.walls)
    ranges = simulate_scan(world, np.array([0.0, 0.0, 0.0]), QUIET)
    angles = QUIET.angles
    ahead = np.argmin(np.abs(angles))
    assert ranges[ahead] == np.float64(4.0)  # through the glass at x = 1
    left = np.argmin(np.abs(angles - np.pi / 2))
    np.testing.assert_allclose(ranges[left], 3.0)
    right = np.argmin(np.abs(angles + np.pi / 2))
    np.testing.assert_allclose(ranges[right], 1.0)
    points = transform_points(np.zeros(3), points_in_sensor(ranges, QUIET))
    on_wall = (
        np.isclose(points[:, 0], 4)
        | np.isclose(points[:, 0], -2)
        | np.isclose(points[:, 1], 3)
        | np.isclose(points[:, 1], -1)
    )
    assert on_wall.all()
    assert ranges.shape == (1081,)


def test_people_are_circles() -> None:
    origin = np.zeros(2)
    directions = np.array([[1.0, 0.0], [0.0, 1.0]])
    ranges = cast_rays(origin, directions, np.empty((0, 2, 2)), np.array([[2.0, 0.0, 0.25]]))
    np.testing.assert_allclose(ranges, [1.75, np.inf])


def test_door_fraction_moves_the_door(scene: FloorScene) -> None:
    ahead = np.argmin(np.abs(QUIET.angles))  # the robot faces the door from WP-E1
    closed = simulate_scan(scene.world, WP_E1, QUIET, door_fractions={"E1": 0.0})
    opened = simulate_scan(scene.world, WP_E1, QUIET, door_fractions={"E1": 1.0})
    np.testing.assert_allclose(closed[ahead], 3.05 - 1.8)
    np.testing.assert_allclose(opened[ahead], 4.45 - 1.8)  # the car's back wall
    default = simulate_scan(scene.world, WP_E1, QUIET)  # a door not given is closed
    np.testing.assert_allclose(default, closed)


def test_noise_dropouts_and_max_range(scene: FloorScene) -> None:
    rng = np.random.default_rng(0)
    truth = simulate_scan(scene.world, WP_E1, QUIET, door_fractions={"E1": 1.0})
    noisy = np.array(
        [
            simulate_scan(scene.world, WP_E1, UTM_30LX, door_fractions={"E1": 1.0}, rng=rng)
            for _ in range(20)
        ]
    )
    dropped = np.isnan(noisy) & np.isfinite(truth)
    assert 0.003 < dropped.mean() < 0.02  # about 1 % of the returns
    near = np.isfinite(truth) & (truth < 10) & np.isfinite(noisy).all(axis=0)
    sigma = (noisy[:, near] - truth[near]).std()
    assert 0.012 < sigma < 0.018  # the near-range sigma, 15 mm
    far = np.isfinite(truth) & (truth > 10) & np.isfinite(noisy).all(axis=0)
    assert 0.02 < (noisy[:, far] - truth[far]).std() < 0.03
    beyond = simulate_scan(
        World(walls=np.array([[[40.0, -50.0], [40.0, 50.0]]])), np.zeros(3), QUIET
    )
    assert np.isinf(beyond).all()  # 40 m is beyond the 30 m range: no return


def test_door_fractions_from_the_emulator_truth(scene: FloorScene) -> None:
    truths = {
        "E1": b'{"t": 3.2, "floor": "1", "position_m": 3.5, "door_fraction": 0.6, "moving": false}',
        "E2": {"t": 3.2, "floor": "3", "position_m": 10.5, "door_fraction": 1.0, "moving": False},
    }
    fractions = door_fractions_from_truth(truths, "1")
    assert fractions == {"E1": 0.6, "E2": 0.0}  # E2 is open on floor 3, not here
    ranges = simulate_scan(scene.world, WP_E1, QUIET, door_fractions=fractions)
    assert np.isfinite(ranges).sum() > 1000
    with pytest.raises(ValueError, match="elevator E1"):
        door_fractions_from_truth({"E1": "{not json"}, "1")
    with pytest.raises(ValueError, match="not in"):
        door_fractions_from_truth({"E1": {"floor": "1", "door_fraction": 2.0}}, "1")
