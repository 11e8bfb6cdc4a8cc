"""The differential-drive base, its odometry, and the follower driving it: limits held, noise
seeded and of the size set, paths followed to their goal without entering inflated cells."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import ndimage

from robot_agent.grid import OccupancyGrid, floor_grid
from robot_agent.motion import (
    BaseLimits,
    BaseState,
    OdometryNoise,
    PathFollower,
    TurnTo,
    WheelOdometry,
    into_car,
    out_of_car,
)
from robot_agent.planner import Path, plan_path
from robot_agent.se2 import wrap_angle
from robot_agent.survey import floor_scene
from site_model import Site

DT = 0.05
LOCALISER_SIGMA = (0.005, 0.005, 0.003)  # the pose estimate's noise (ICP's few mm)


def drive(controller, state: BaseState, rng, *, grid: OccupancyGrid | None = None, limit_s=200.0):
    """Run `controller` on the base from the estimate (truth + noise) until it arrives;
    the final state, the time taken, the true poses where the base was in a blocked cell."""
    t, blocked = 0.0, []
    while t < limit_s:
        estimate = state.pose + rng.normal(0.0, LOCALISER_SIGMA)
        command = controller.command(estimate)
        if command.arrived:
            return state, t, blocked
        state = state.step(command.v, command.w, DT)
        t += DT
        if grid is not None and grid.is_blocked(state.pose[None, :2])[0]:
            blocked.append(state.pose)
    raise AssertionError(f"not arrived in {limit_s} s, at {state.pose}")


def test_velocity_and_acceleration_limits() -> None:
    state = BaseState(0.0, 0.0, 0.0)
    state = state.step(10.0, -10.0, 0.1)
    assert state.v == pytest.approx(0.05) and state.w == pytest.approx(-0.15)
    for _ in range(100):
        state = state.step(10.0, -10.0, 0.1)
    assert state.v == 0.5 and state.w == -1.0
    stopped = state.step(0.0, 0.0, 0.1)
    assert stopped.v == pytest.approx(0.45) and stopped.w == pytest.approx(-0.85)
    with pytest.raises(ValueError, match="dt must be > 0"):
        state.step(0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        state.step(math.nan, 0.0, 0.1)
    with pytest.raises(ValueError, match="v_max must be > 0"):
        BaseLimits(v_max=0.0)


def test_arcs_are_integrated_exactly() -> None:
    state = BaseState(0.0, 0.0, 0.0, v=0.5, w=0.5)  # a circle of radius 1 m, 4 pi s round
    for _ in range(400):
        state = state.step(0.5, 0.5, 4 * math.pi / 400)
    assert np.allclose(state.pose, [0.0, 0.0, 0.0], atol=1e-9)
    half = BaseState(0.0, 0.0, 0.0, v=0.5, w=0.5).step(0.5, 0.5, 2 * math.pi)
    assert np.allclose(half.pose[:2], [0.0, 2.0], atol=1e-9)


def test_odometry_noise_is_seeded_and_a_few_percent() -> None:
    def run(seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        odometry = WheelOdometry(np.zeros(3), rng)
        state = BaseState(0.0, 0.0, 0.0, v=0.5)
        for _ in range(200):  # 10 m straight
            after = state.step(0.5, 0.0, 0.1)
            odometry.update(state, after)
            state = after
        return odometry.pose - state.pose

    assert np.array_equal(run(3), run(3))
    errors = np.array([np.hypot(*run(seed)[:2]) for seed in range(60)])
    assert 0.05 < np.median(errors) < 0.6  # of 10 m: a few %
    rng = np.random.default_rng(0)
    odometry = WheelOdometry(np.array([1.0, 2.0, 0.5]), rng)
    still = BaseState(1.0, 2.0, 0.5)
    assert np.array_equal(odometry.update(still, still), np.zeros(3))
    spin = WheelOdometry(np.zeros(3), rng, OdometryNoise(wheel_sigma=0.0, scale_sigma=0.0))
    turned = BaseState(0.0, 0.0, 0.0).step(0.0, 1.0, 0.5)
    assert np.allclose(spin.update(BaseState(0.0, 0.0, 0.0), turned), [0.0, 0.0, turned.theta])


def test_turn_to_reverses_on_the_spot() -> None:
    rng = np.random.default_rng(1)
    start = BaseState(16.0, 3.75, math.pi / 2)
    end, seconds, _ = drive(TurnTo(-math.pi / 2), start, rng)
    assert abs(wrap_angle(end.theta + math.pi / 2)) < 0.06
    assert np.hypot(end.x - 16.0, end.y - 3.75) < 1e-9
    assert seconds < 6.0  # 180 degrees at up to 1 rad/s


def test_the_ride_drives_straight_through_the_door(site: Site) -> None:
    scene = floor_scene(site, "1")
    grid = floor_grid(scene)
    rng = np.random.default_rng(2)
    e1 = scene.elevator("E1")
    assert np.hypot(*(e1.inside - e1.outside)) == pytest.approx(1.95)
    state = BaseState(*e1.outside, math.pi / 2)
    poses = []
    for controller in (PathFollower(into_car(e1)), TurnTo(-math.pi / 2)):
        state, _, blocked = drive(controller, state, rng, grid=grid)
        assert not blocked
        poses.append(state.pose)
    follower = PathFollower(out_of_car(e1))
    t, lateral = 0.0, 0.0
    while not (command := follower.command(state.pose)).arrived:
        state = state.step(command.v, command.w, DT)
        lateral = max(lateral, abs(state.x - 16.0))
        t += DT
    assert np.hypot(*(poses[0][:2] - e1.inside)) < 0.05
    assert np.hypot(*(state.pose[:2] - e1.outside)) < 0.05
    assert abs(wrap_angle(state.theta + math.pi / 2)) < 0.05
    assert lateral < 0.01  # straight through the door: 0.15 m to spare on each side


def test_the_follower_turns_in_place_when_facing_away() -> None:
    path = Path(np.array([[0.0, 0.0], [2.0, 0.0]]), 0.0)
    follower = PathFollower(path)
    command = follower.command(np.array([0.0, 0.0, math.pi]))
    assert command.v == 0.0 and command.w != 0.0 and not command.arrived


def _reachable(grid: OccupancyGrid, goal: np.ndarray) -> np.ndarray:
    """Centres of the free cells joined to the goal's."""
    labels, _ = ndimage.label(~grid.blocked)
    ij, _ = grid.cells(goal[None, :2])
    return grid.centres(np.argwhere(labels == labels[ij[0, 0], ij[0, 1]]))


FLOORS: dict[str, tuple[OccupancyGrid, list[np.ndarray], list[np.ndarray]]] = {}


def _floor(site: Site, name: str):
    if name not in FLOORS:
        grid = floor_grid(floor_scene(site, name))
        goals = [np.array([w.x, w.y, w.theta]) for w in site.floor(name).waypoints.values()]
        FLOORS[name] = (grid, goals, [_reachable(grid, g) for g in goals])
    return FLOORS[name]


@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    floor=st.sampled_from(["0", "1"]),
    goal_index=st.integers(0, 10),
    start_fraction=st.floats(0.0, 1.0, exclude_max=True),
    heading=st.floats(-math.pi, math.pi),
    seed=st.integers(0, 2**16),
)
def test_from_random_free_starts_the_follower_reaches_the_goal(
    site: Site, floor: str, goal_index: int, start_fraction: float, heading: float, seed: int
) -> None:
    grid, goals, reachable = _floor(site, floor)
    goal = goals[goal_index % len(goals)]
    free = reachable[goal_index % len(goals)]
    start = free[int(start_fraction * free.shape[0])]
    path = plan_path(grid, start, goal)
    rng = np.random.default_rng(seed)
    end, _, blocked = drive(PathFollower(path), BaseState(*start, heading), rng, grid=grid)
    assert not blocked, f"entered inflated cells at {blocked[:3]}"
    assert np.hypot(*(end.pose[:2] - goal[:2])) <= 0.05
    assert abs(wrap_angle(end.theta - goal[2])) <= 0.05 + 3 * LOCALISER_SIGMA[2]
