"""Door-state detection (paper Sections 2.4, 4.2) and the car-occupancy check, on emulated door
cycles: the debounced state must be right on every frame, allowing only the debounce lag."""

from __future__ import annotations

import numpy as np
import pytest

from robot_agent.door_state import (
    CarOccupancy,
    Debounced,
    DoorState,
    car_occupancy,
    debounce,
    read_door,
)
from robot_agent.elevator_geometry import elevator_geometry
from robot_agent.errors import ElevatorGeometryError
from robot_agent.lidar_sim import simulate_scan
from robot_agent.scan import UTM_30LX, points_in_sensor
from robot_agent.se2 import transform_points
from robot_agent.survey import FloorScene
from site_model import ElevatorSpec, FloorSpec, Waypoint
from tests.robot_agent.conftest import WP_E1

FRAMES = 3  # debounce window


def door_cycle(rate_hz: float = 10.0) -> np.ndarray:
    """Door fraction per scan: closed 1 s, opens in 2.5 s, dwells 4 s, closes in 3 s, closed
    1 s, opens again in 2.5 s (the emulator's timing of E1 in the example site)."""
    t = np.arange(0.0, 16.5, 1.0 / rate_hz)
    knots_t = [0.0, 1.0, 3.5, 7.5, 10.5, 11.5, 14.0, 16.5]
    knots_f = [0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0]
    return np.interp(t, knots_t, knots_f)


def scan_in_map(scene: FloorScene, fraction: float, rng, pose=WP_E1, people=None) -> np.ndarray:
    ranges = simulate_scan(
        scene.world, pose, UTM_30LX, door_fractions={"E1": fraction}, people=people, rng=rng
    )
    return transform_points(pose, points_in_sensor(ranges, UTM_30LX))


def test_rectangles_follow_the_waypoint_convention(scene: FloorScene) -> None:
    e1 = scene.elevator("E1")
    np.testing.assert_allclose(e1.door_centre, [16.0, 3.05])
    np.testing.assert_allclose(e1.u, [0.0, 1.0])
    corners = e1.door_rectangles.corners()
    assert corners[:, :, 0].min() > 15.55 and corners[:, :, 0].max() < 16.45  # inside the jambs
    depth = corners[:, :, 1] - 3.05  # straddle the door plane: 0.12 m out, 0.06 m in
    np.testing.assert_allclose([depth.min(), depth.max()], [-0.12, 0.06])
    np.testing.assert_allclose(e1.car.corners()[0].min(axis=0), [15.3, 3.05])
    np.testing.assert_allclose(e1.car.corners()[0].max(axis=0), [16.7, 4.45])
    assert scene.elevator("E2").door_centre[0] == pytest.approx(13.0)


def test_a_rotated_elevator_gets_rotated_rectangles() -> None:
    """An elevator entered along -x (door on a west wall) works the same way."""
    spec = ElevatorSpec.model_validate(
        {
            "id": "W",
            "floors": ["a", "b"],
            "capacity": {"robots": 1},
            "adapter": {"type": "none"},
            "outside_waypoint": "O",
            "inside_waypoint": "I",
        }
    )
    floor = FloorSpec(
        name="a",
        elevation=0.0,
        waypoints={"O": Waypoint(x=5.0, y=2.0), "I": Waypoint(x=3.0, y=2.0)},
    )
    west = elevator_geometry(spec, floor)
    np.testing.assert_allclose(west.door_centre, [3.7, 2.0])
    door = np.column_stack((np.full(90, 3.7), np.linspace(1.56, 2.44, 90)))
    assert read_door(door, west).state is DoorState.CLOSED
    assert read_door(door[door[:, 1] > 1.86], west).state is DoorState.OPENING
    too_close = floor.model_copy(
        update={"waypoints": {"O": Waypoint(x=3.2, y=2.0), "I": Waypoint(x=3.0, y=2.0)}}
    )
    with pytest.raises(ElevatorGeometryError):
        elevator_geometry(spec, too_close)


def test_each_stage_of_figure_12(scene: FloorScene) -> None:
    rng = np.random.default_rng(0)
    e1 = scene.elevator("E1")
    expected = {0.0: DoorState.CLOSED, 0.5: DoorState.OPENING, 0.85: DoorState.TWO_THIRDS_OPEN}
    expected[1.0] = DoorState.OPEN
    for fraction, state in expected.items():
        assert read_door(scan_in_map(scene, fraction, rng), e1).state is state


def test_debounced_state_is_right_on_every_frame_of_a_door_cycle(scene: FloorScene) -> None:
    rng = np.random.default_rng(1)
    e1 = scene.elevator("E1")
    fractions = door_cycle()
    truth = [DoorState.from_empty(e1.empty_rectangles_at(f)) for f in fractions]
    filtered = Debounced()
    reported = []
    for fraction in fractions:
        reading = read_door(scan_in_map(scene, fraction, rng), e1)
        filtered = debounce(filtered, reading.state, frames=FRAMES)
        reported.append(filtered.reported)
    assert reported[: FRAMES - 1] == [None] * (FRAMES - 1)
    for i in range(FRAMES - 1, len(fractions)):
        # right now, or still the state of at most FRAMES - 1 scans ago (the debounce lag)
        allowed = {truth[j] for j in range(max(0, i - FRAMES), i + 1)}
        assert reported[i] in allowed, (i, fractions[i], reported[i], truth[i])
        if len(set(truth[i - FRAMES - 1 : i + 1])) == 1:  # settled: exactly right
            assert reported[i] is truth[i], (i, fractions[i])
    assert set(reported[FRAMES:]) == set(DoorState)  # every stage was seen


def test_one_noisy_scan_does_not_flip_the_state(scene: FloorScene) -> None:
    rng = np.random.default_rng(2)
    e1 = scene.elevator("E1")
    filtered = Debounced()
    for _ in range(5):
        filtered = debounce(filtered, read_door(scan_in_map(scene, 0.0, rng), e1).state)
    assert filtered.reported is DoorState.CLOSED
    blind = read_door(np.empty((0, 2)), e1)  # a scan with no returns at the door
    assert blind.state is DoorState.OPEN
    filtered = debounce(filtered, blind.state)
    assert filtered.reported is DoorState.CLOSED
    filtered = debounce(filtered, read_door(scan_in_map(scene, 0.0, rng), e1).state)
    assert filtered.reported is DoorState.CLOSED


def test_a_stray_point_does_not_close_an_open_door(scene: FloorScene) -> None:
    e1 = scene.elevator("E1")
    points = scan_in_map(scene, 1.0, np.random.default_rng(3))
    stray = np.vstack((points, e1.door_rectangles.centres[1]))
    assert read_door(stray, e1).state is DoorState.OPEN


def test_people_standing_in_the_car_do_not_close_its_open_door(scene: FloorScene) -> None:
    """Seven people in a car (where the simulated robots see them: 0.3 m from the door plane,
    at the jambs and further in) leave an open door open, and the car crowded; with a pose
    error too. Rectangles reaching 0.12 m into the car read it two thirds open or opening on
    every scan (a demo's robot then gave its ride up at the door)."""
    e1 = scene.elevator("E1")
    lateral = np.array([e1.u[1], -e1.u[0]])
    spots = ((1, -1), (1, 1), (-1, -1), (-1, 1), (1, 0), (0, -1), (0, 1))
    people = np.array([[*(e1.inside + e1.u * s * 0.4 + lateral * t * 0.45), 0.2] for s, t in spots])
    rng = np.random.default_rng(7)
    for believed in (WP_E1, WP_E1 + np.array([-0.03, 0.03, -np.deg2rad(0.5)])):
        for _ in range(20):
            ranges = simulate_scan(
                scene.world, WP_E1, UTM_30LX, door_fractions={"E1": 1.0}, people=people, rng=rng
            )
            points = transform_points(believed, points_in_sensor(ranges, UTM_30LX))
            door = read_door(points, e1).state
            assert door is DoorState.OPEN
            assert car_occupancy(points, e1, door).occupancy is CarOccupancy.CROWDED
    closed = scan_in_map(scene, 0.0, rng, people=people)
    assert read_door(closed, e1).state is DoorState.CLOSED


def test_occupancy_clear_crowded_and_unknown(scene: FloorScene) -> None:
    rng = np.random.default_rng(4)
    e1 = scene.elevator("E1")
    empty = scan_in_map(scene, 1.0, rng)
    assert car_occupancy(empty, e1, DoorState.OPEN).occupancy is CarOccupancy.CLEAR
    for person in ([16.0, 3.9, 0.2], [15.6, 4.2, 0.15], [16.4, 3.4, 0.2]):
        crowded = scan_in_map(scene, 1.0, rng, people=np.array([person]))
        reading = car_occupancy(crowded, e1, read_door(crowded, e1).state)
        assert reading.occupancy is CarOccupancy.CROWDED, person
    robot = scan_in_map(scene, 1.0, rng, people=np.array([[16.0, 4.0, 0.3]]))
    assert car_occupancy(robot, e1, DoorState.OPEN).occupancy is CarOccupancy.CROWDED
    closed = scan_in_map(scene, 0.0, rng)
    assert car_occupancy(closed, e1, DoorState.CLOSED).occupancy is CarOccupancy.UNKNOWN


def test_person_outside_the_car_does_not_make_it_crowded(scene: FloorScene) -> None:
    rng = np.random.default_rng(5)
    e1 = scene.elevator("E1")
    hall = scan_in_map(scene, 1.0, rng, people=np.array([[17.5, 2.5, 0.2]]))
    assert car_occupancy(hall, e1, DoorState.OPEN).occupancy is CarOccupancy.CLEAR


def test_detection_survives_a_pose_error(scene: FloorScene) -> None:
    """The robot's own pose is from ICP: 3 cm and 0.5 degrees off, the reading holds."""
    rng = np.random.default_rng(6)
    e1 = scene.elevator("E1")
    for fraction, state in ((0.0, DoorState.CLOSED), (1.0, DoorState.OPEN)):
        ranges = simulate_scan(
            scene.world, WP_E1, UTM_30LX, door_fractions={"E1": fraction}, rng=rng
        )
        believed = WP_E1 + np.array([0.03, -0.03, np.deg2rad(0.5)])
        points = transform_points(believed, points_in_sensor(ranges, UTM_30LX))
        assert read_door(points, e1).state is state
