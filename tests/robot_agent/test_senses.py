"""The simulated robot's senses in the loop, on the paper building: the floor maps, ICP
tracking along the corridor from noisy odometry, a kidnapped robot, the door watcher along
door cycles, a crowded car, the view from inside the car at a stop, and bad input."""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pytest

from robot_agent.door_state import DoorState
from robot_agent.errors import ScanError, SensesError
from robot_agent.floor_maps import FloorMaps
from robot_agent.localiser import Fix
from robot_agent.motion import BaseState, WheelOdometry
from robot_agent.scan import UTM_30LX
from robot_agent.se2 import compose, wrap_angle
from robot_agent.senses import DoorWatcher, Percept, Senses
from robot_agent.survey import survey_poses
from site_model import Site

WP_E1 = np.array([16.0, 1.8, np.pi / 2])
WP_E1I = np.array([16.0, 3.75, np.pi / 2])
FRAMES = 3
PERSON_IN_E1 = np.array([[16.3, 4.0, 0.2]])


@pytest.fixture(scope="module")
def maps(site: Site, tmp_path_factory: pytest.TempPathFactory) -> FloorMaps:
    return FloorMaps(site, cache_dir=tmp_path_factory.mktemp("maps"))


def _error_m(percept: Percept, truth: np.ndarray) -> float:
    return float(np.hypot(*(percept.pose_estimate[:2] - truth[:2])))


def _odometry(seed: int) -> WheelOdometry:
    """The base's wheel odometry (`robot_agent.motion`), seeded."""
    return WheelOdometry(np.zeros(3), np.random.default_rng(seed))


def _drive(
    senses: Senses,
    poses: np.ndarray,
    odometry: WheelOdometry,
    *,
    floor: str = "1",
    fractions: Iterable[float] | None = None,
    people: np.ndarray | None = None,
) -> list[Percept]:
    """Step the senses along true poses ``(P, 3)`` (the first is where the robot is), with the
    door of E1 at `fractions` (one per step; closed if None) and E2 closed."""
    steps = poses.shape[0] - 1
    door = list(fractions) if fractions is not None else [0.0] * steps
    assert len(door) == steps
    return [
        senses.step(
            true_pose=b,
            floor=floor,
            odometry=odometry.update(BaseState(*a), BaseState(*b)),
            door_fractions={"E1": f, "E2": 0.0},
            people=people,
        )
        for a, b, f in zip(poses[:-1], poses[1:], door, strict=True)
    ]


def _corridor(step_m: float = 0.05) -> np.ndarray:
    """A weaving path along the corridor, 2 to 28 m, heading along travel: ``(P, 3)``."""
    path = survey_poses(np.array([[2.0, 1.5], [28.0, 1.5]]), step_m)
    path[:, 1] += 0.3 * np.sin(path[:, 0] / 3.0)
    path[:, 2] = np.arctan2(np.gradient(path[:, 1]), np.gradient(path[:, 0]))
    return path


def _standing(pose: np.ndarray, scans: int) -> np.ndarray:
    return np.repeat(pose[None, :], scans + 1, axis=0)


def test_floors_sharing_a_geometry_file_share_one_map_cached_on_disk(
    site: Site, maps: FloorMaps
) -> None:
    typical = maps.floor("1")
    assert maps.floor("3").grid is typical.grid and maps.floor("2").point_map is typical.point_map
    assert maps.floor("2").scene.floor == "2"
    ground = maps.floor("0")
    assert maps.floor("-1").grid is ground.grid and ground.grid is not typical.grid
    builds = {b.geometry.name: b for b in maps.builds}
    assert set(builds) == {"typical.yaml", "ground.yaml"}
    assert builds["typical.yaml"].floors == ("1", "2", "3")
    assert builds["ground.yaml"].floors == ("-1", "0")
    assert all(b.origin == "surveyed" and b.map_s > 0 and b.grid_s > 0 for b in builds.values())
    assert builds["typical.yaml"].points == len(typical.point_map)
    # a second process loads the surveyed map from the cache folder
    again = FloorMaps(site, cache_dir=maps.cache_dir)
    np.testing.assert_array_equal(
        again.floor("2").point_map.points_in_map, typical.point_map.points_in_map
    )
    assert [b.origin for b in again.builds] == ["cache"]


def test_a_broken_cache_file_is_rebuilt(site: Site, maps: FloorMaps, tmp_path: Path) -> None:
    maps.floor("1")
    (name,) = [p.name for p in maps.cache_dir.glob("typical-*.npz")] if maps.cache_dir else []
    (tmp_path / name).write_bytes(b"not a map")
    rebuilt = FloorMaps(site, cache_dir=tmp_path).floor("1")
    np.testing.assert_array_equal(
        rebuilt.point_map.points_in_map, maps.floor("1").point_map.points_in_map
    )


def test_icp_tracks_the_truth_along_the_corridor_from_noisy_odometry(maps: FloorMaps) -> None:
    path = _corridor()  # 0.05 m a scan: 0.5 m/s at 10 Hz
    senses = Senses(maps, floor="1", pose=path[0], seed=1)
    percepts = _drive(senses, path, _odometry(2))
    errors = np.array([_error_m(p, t) for p, t in zip(percepts, path[1:], strict=True)])
    headings = np.array(
        [
            abs(wrap_angle(p.pose_estimate[2] - t[2]))
            for p, t in zip(percepts, path[1:], strict=True)
        ]
    )
    # measured (seeds 1, 2): median 3 mm, p95 9 mm, max 15 mm
    assert np.percentile(errors, 95) < 0.02 and errors.max() < 0.04
    assert np.percentile(headings, 95) < np.deg2rad(0.5)
    assert all(p.pose_ok and p.fix is Fix.ICP for p in percepts)
    assert senses.localiser.lost_scans == 0
    # odometry alone would have drifted far more
    dead = path[0].copy()
    odometry = _odometry(2)
    for a, b in itertools.pairwise(path):
        dead = compose(dead, odometry.update(BaseState(*a), BaseState(*b)))
    assert np.hypot(*(dead[:2] - path[-1][:2])) > 5 * np.percentile(errors, 95)


@pytest.mark.parametrize(("seed", "jump"), [(0, 2.5), (1, -2.0), (2, 1.5), (3, 6.0), (4, 10.0)])
def test_a_kidnapped_robot_is_relocalised_or_reported_lost(
    maps: FloorMaps, seed: int, jump: float
) -> None:
    """Carried `jump` m along the corridor (and 0.6 m across, 0.2 rad) unseen by odometry:
    never a trusted pose more than 5 cm off; back within 5 cm once trusted again."""
    start = np.array([6.0 + 3 * seed, 1.5, 0.0])
    senses = Senses(maps, floor="1", pose=start, seed=10 + seed)
    odometry = _odometry(20 + seed)
    before = start + np.outer(np.arange(11) * 0.05, [1.0, 0.0, 0.0])
    assert all(p.pose_ok for p in _drive(senses, before, odometry))
    kidnapped = before[-1] + np.array([jump, 0.6, 0.2])
    after = kidnapped + np.outer(np.arange(21) * 0.05, [np.cos(0.2), np.sin(0.2), 0.0])
    carried = senses.step(true_pose=after[0], floor="1", odometry=np.zeros(3))  # unseen
    percepts = [carried, *_drive(senses, after, odometry)]
    errors = [_error_m(p, t) for p, t in zip(percepts, after, strict=True)]
    assert all(e < 0.05 for p, e in zip(percepts, errors, strict=True) if p.pose_ok), errors
    lost = [p for p in percepts if not p.pose_ok]
    assert senses.localiser.lost_scans == len(lost) > 0 or percepts[0].fix is Fix.RELOCALISED
    assert all(p.door is None for p in lost)
    if abs(jump) > 3.0:  # beyond relocalisation's reach: lost throughout
        assert len(lost) == len(percepts)


def _door_cycle(rate_hz: float = 10.0) -> np.ndarray:
    """E1's door per scan, the emulator's timing: closed 1 s, opens in 2.5 s, open 4 s,
    closes in 3 s, closed 1 s."""
    t = np.arange(0.0, 11.5, 1.0 / rate_hz)
    return np.interp(t, [0.0, 1.0, 3.5, 7.5, 10.5, 11.5], [0.0, 0.0, 1.0, 1.0, 0.0, 0.0])


def test_the_hall_view_reads_the_door_opening_and_says_open_only_once_fully_open(
    maps: FloorMaps,
) -> None:
    fractions = _door_cycle()
    senses = Senses(maps, floor="1", pose=WP_E1 + np.array([0.03, -0.02, 0.01]), seed=5)
    percepts = _drive(senses, _standing(WP_E1, fractions.size), _odometry(6), fractions=fractions)
    views = [p.door for p in percepts]
    assert all(v is not None and v.elevator_id == "E1" and not v.inside for v in views)
    e1 = maps.scene("1").elevator("E1")
    truth = [DoorState.from_empty(e1.empty_rectangles_at(f)) for f in fractions]
    read = [v.state for v in views if v is not None]
    # the reading is the truth but for one scan at a change of level
    wrong = [i for i, (r, t) in enumerate(zip(read, truth, strict=True)) if r is not t]
    assert all(truth[i - 1] is not truth[i] or truth[i] is not truth[i + 1] for i in wrong)
    levels = [s for i, s in enumerate(read) if i == 0 or s is not read[i - 1]]
    assert levels[:4] == [
        DoorState.CLOSED,
        DoorState.OPENING,
        DoorState.TWO_THIRDS_OPEN,
        DoorState.OPEN,
    ]
    is_open = [v.open for v in views if v is not None]
    first_open, first_read = is_open.index(True), read.index(DoorState.OPEN)
    assert first_open == first_read + FRAMES - 1  # the debounce: 3 scans in a row
    assert all(truth[i] is DoorState.OPEN for i in range(len(is_open)) if is_open[i])
    assert fractions[first_open] > 0.95 and not is_open[-1]  # closed again at the end
    assert not any(v.crowded for v in views if v is not None)


def test_people_in_the_car_make_it_crowded_once_the_door_is_open(maps: FloorMaps) -> None:
    fractions = np.r_[np.zeros(5), np.ones(6)]
    senses = Senses(maps, floor="1", pose=WP_E1, seed=7)
    percepts = _drive(
        senses,
        _standing(WP_E1, fractions.size),
        _odometry(8),
        fractions=fractions,
        people=PERSON_IN_E1,
    )
    views = [p.door for p in percepts]
    assert all(v is not None for v in views)
    assert [v.crowded for v in views if v is not None] == [v.open for v in views if v is not None]
    assert views[-1] is not None and views[-1].open and views[-1].crowded
    watcher = DoorWatcher(maps.scene("1").elevator("E1"))
    with pytest.raises(SensesError, match=r"shape \(N, 2\)"):
        watcher.update(np.zeros((4, 3)))


def test_inside_the_car_facing_the_door_it_sees_the_door_open_at_a_stop(maps: FloorMaps) -> None:
    """Drive in (door open), turn to face the door, the door closes, the car travels, the
    door opens at floor 0: the robot sees it open from inside, then leaves on floor 0."""
    odometry = _odometry(9)
    senses = Senses(maps, floor="1", pose=WP_E1, seed=11)
    steps = round((WP_E1I[1] - WP_E1[1]) / 0.05)
    enter = WP_E1 + np.outer(np.linspace(0.0, 1.0, steps + 1), WP_E1I - WP_E1)
    turn = WP_E1I + np.outer(np.linspace(0.0, 1.0, 19), [0.0, 0.0, np.pi])
    entering = _drive(senses, enter, odometry, fractions=np.ones(steps))
    turning = _drive(senses, turn, odometry, fractions=np.ones(18))
    facing = turn[-1]
    closing = np.r_[np.linspace(1.0, 0.0, 31)[1:], np.zeros(20)]
    closed = _drive(senses, _standing(facing, closing.size), odometry, fractions=closing)
    opening = _door_cycle()[10:60]  # at floor 0: opens in 2.5 s, stays open
    stop = _drive(senses, _standing(facing, opening.size), odometry, floor="0", fractions=opening)
    percepts = entering + turning + closed + stop
    truths = np.vstack((enter[1:], turn[1:], np.repeat(facing[None], closing.size + 50, 0)))
    errors = [_error_m(p, t) for p, t in zip(percepts, truths, strict=True)]
    assert max(errors) < 0.05, max(errors)  # measured: 9 mm
    car = maps.scene("1").elevator("E1").car
    in_car = [p for p in percepts if car.inside_any(p.pose_estimate[None, :2])[0]]
    assert len(in_car) > 100 and all(p.pose_ok for p in in_car)
    assert {p.fix for p in in_car} <= {Fix.IN_CAR, Fix.ODOMETRY}
    assert closed[-1].door is not None and closed[-1].door.state is DoorState.CLOSED
    views = [p.door for p in stop]
    assert all(v is not None and v.inside and v.elevator_id == "E1" for v in views)
    assert views[0] is not None and not views[0].open
    assert views[-1] is not None and views[-1].open and not views[-1].crowded
    # out on floor 0: the agent tells the localiser, which tracks on floor 0's map
    senses.set_floor("0", stop[-1].pose_estimate)
    leave = facing + np.outer(np.linspace(0.0, 1.0, steps + 1), [0.0, WP_E1[1] - WP_E1I[1], 0.0])
    out = _drive(senses, leave, odometry, floor="0", fractions=np.ones(steps))
    assert out[-1].floor == "0" and out[-1].fix is Fix.ICP and _error_m(out[-1], leave[-1]) < 0.02


def test_the_door_is_not_read_when_out_of_view_or_away_from_an_elevator(maps: FloorMaps) -> None:
    senses = Senses(maps, floor="1", pose=WP_E1, seed=12)
    facing_away = np.array([16.0, 1.8, -np.pi / 2])
    turn = WP_E1 + np.outer(np.linspace(0.0, 1.0, 10), facing_away - WP_E1)
    percepts = _drive(senses, turn, _odometry(13), fractions=np.ones(9))
    assert percepts[0].door is not None and percepts[0].door.elevator_id == "E1"
    assert percepts[-1].door is None  # the door is behind the laser's blind wedge
    at_e2 = senses.step(
        true_pose=np.array([13.0, 1.8, np.pi / 2]),
        floor="1",
        odometry=np.array([0.0, -3.0, np.pi]),  # from facing away at E1 to facing E2
    )
    assert at_e2.door is not None and at_e2.door.elevator_id == "E2"
    assert at_e2.door.debounced is None  # a new watcher: its debounce starts afresh
    far = np.array([5.0, 1.5, np.pi / 2])
    assert (
        Senses(maps, floor="1", pose=far, seed=1)
        .step(true_pose=far, floor="1", odometry=np.zeros(3))
        .door
        is None
    )


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"floor": "9"}, "no floor '9'"),
        ({"true_pose": np.zeros(2)}, "the true pose must be 3 finite numbers"),
        ({"true_pose": [16.0, np.nan, 0.0]}, "the true pose must be 3 finite"),
        ({"odometry": "fast"}, "odometry increment must be 3 numbers"),
        ({"door_fractions": {"E9": 1.0}}, "unknown elevator 'E9'"),
        ({"door_fractions": {"E1": 1.5}}, r"door fraction 1.5 not in \[0, 1\]"),
        ({"door_fractions": {"E1": True}}, "is not a number"),
        ({"people": np.zeros((2, 2))}, r"people must have shape \(C, 3\)"),
        ({"people": np.array([[16.0, 4.0, -0.2]])}, "positive radii"),
    ],
)
def test_bad_input_is_a_clear_error(maps: FloorMaps, change: dict, message: str) -> None:
    senses = Senses(maps, floor="1", pose=WP_E1, seed=0)
    step = {"true_pose": WP_E1, "floor": "1", "odometry": np.zeros(3)} | change
    with pytest.raises(SensesError, match=message):
        senses.step(**step)
    assert np.array_equal(senses.localiser.pose, WP_E1) and not senses.localiser.counts


def test_bad_set_up_and_scans_are_clear_errors(site: Site, maps: FloorMaps) -> None:
    with pytest.raises(SensesError, match=r"no floor '7' \(floors: -1, 0, 1, 2, 3\)"):
        Senses(maps, floor="7", pose=WP_E1, seed=0)
    senses = Senses(maps, floor="1", pose=WP_E1, seed=0)
    with pytest.raises(SensesError, match="no floor 'roof'"):
        senses.set_floor("roof", WP_E1)
    with pytest.raises(SensesError, match="must be 3 finite"):
        senses.set_floor("2", np.zeros((3, 1)))
    assert senses.localiser.floor == "1"  # a refused change changes nothing
    with pytest.raises(ScanError, match="has 100 ranges, the laser has 1081 beams"):
        senses.localiser.correct(np.ones(100))
    with pytest.raises(SensesError, match="resolution must be positive"):
        FloorMaps(site, resolution_m=0.0)
    bare = site.model_copy(
        update={"floors": [f.model_copy(update={"geometry": None}) for f in site.floors]}
    )
    with pytest.raises(SensesError, match="floor '1' has no geometry file"):
        FloorMaps(bare).floor("1")
    with pytest.raises(SensesError, match="frames"):
        DoorWatcher(maps.scene("1").elevator("E1"), frames=0)
    assert UTM_30LX.beams == senses.lidar.scan("1", WP_E1).shape[0]
