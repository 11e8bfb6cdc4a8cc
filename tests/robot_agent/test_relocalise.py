"""Relocalisation within a floor: from a last good pose 1 to 3 m off along the corridor, or
from the elevator's inside waypoint after a ride, the pose comes back right or is refused;
never a confident wrong pose."""

from __future__ import annotations

import numpy as np
import pytest

from robot_agent.errors import ScanError
from robot_agent.lidar_sim import simulate_scan
from robot_agent.nearest import NearestPointGrid
from robot_agent.relocalise import relocalise
from robot_agent.scan import UTM_30LX, points_in_sensor
from robot_agent.se2 import wrap_angle
from robot_agent.survey import FloorScene
from tests.robot_agent.test_icp import _scan


def _right(estimate: np.ndarray, truth: np.ndarray) -> bool:
    position = np.hypot(*(estimate[:2] - truth[:2]))
    return bool(position < 0.05 and abs(wrap_angle(estimate[2] - truth[2])) < np.deg2rad(1.0))


def test_from_a_last_good_pose_1_to_3_m_off_along_the_corridor(
    scene: FloorScene, grid: NearestPointGrid
) -> None:
    rng = np.random.default_rng(21)
    recovered = 0
    trials = 24
    for _ in range(trials):
        truth = np.array(
            [rng.uniform(3.0, 27.0), rng.uniform(0.8, 2.2), rng.uniform(-np.pi, np.pi)]
        )
        off = rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 3.0)
        last_good = truth + np.array([off, rng.normal(0, 0.1), np.deg2rad(rng.normal(0, 5))])
        points = _scan(scene, truth, rng, door=rng.choice([0.0, 1.0]))
        outcome = relocalise(grid, points, last_good=last_good)
        assert outcome.hypotheses > 100 and outcome.refined >= 12
        if outcome.ok:
            assert _right(outcome.map_from_sensor, truth), (truth, last_good, outcome)
            assert outcome.score - outcome.runner_up >= 0.1
            recovered += 1
    assert recovered >= 0.8 * trials


@pytest.mark.parametrize("elevator", ["E1", "E2"])
def test_after_a_ride_from_the_inside_waypoint(
    scene: FloorScene, grid: NearestPointGrid, elevator: str
) -> None:
    """In the car with the door open, facing out: the waypoint prior (the two cars are 3 m
    apart and look alike from inside) gives the right pose or none."""
    rng = np.random.default_rng(22)
    car = scene.elevator(elevator)
    facing_out = float(np.arctan2(-car.u[1], -car.u[0]))
    prior = np.array([*car.inside, facing_out])
    for _ in range(4):
        truth = prior + np.array([*rng.normal(0, 0.08, 2), np.deg2rad(rng.normal(0, 3))])
        points = _scan_with_door(scene, truth, rng, elevator)
        outcome = relocalise(grid, points, prior=prior)
        assert not outcome.ok or _right(outcome.map_from_sensor, truth), outcome


def _scan_with_door(
    scene: FloorScene, pose: np.ndarray, rng: np.random.Generator, elevator: str
) -> np.ndarray:
    ranges = simulate_scan(scene.world, pose, UTM_30LX, door_fractions={elevator: 1.0}, rng=rng)
    return points_in_sensor(ranges, UTM_30LX)


def test_needs_a_pose_to_start_from(grid: NearestPointGrid) -> None:
    with pytest.raises(ScanError, match="prior or last good"):
        relocalise(grid, np.ones((10, 2)))
    with pytest.raises(ScanError, match="shape"):
        relocalise(grid, np.ones(10), prior=np.zeros(3))
