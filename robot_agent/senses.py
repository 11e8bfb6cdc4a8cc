"""A simulated robot's perception in the loop: its laser, its pose on the floor map, its doors.

`Senses` is what the robot agent calls at the scan rate. Each `Senses.step` takes what the
simulated base and the emulator know (the true pose and floor, the odometry since the last
scan, the door fractions of the cars on that floor, the people in a car) and returns what the
robot perceives (`Percept`): the pose estimate and whether to trust it, the door of the
elevator it is at or in (`DoorView`), and the scan itself. Its parts, usable alone:

- `Lidar`: the simulated UTM-30LX of one robot (`robot_agent.lidar_sim`), seeded per robot;
- `robot_agent.localiser.Localiser`: predict by odometry, correct by ICP, relocalise when
  lost, and in a car trust only what the car's walls fix;
- `DoorWatcher`: one elevator's door from the hall waypoint or from inside the car
  (`robot_agent.door_state`: three rectangles, debounce, car occupancy).

The localiser keeps the floor it believes it is on; the simulated laser scans the true one.
The robot does not learn the floor from its laser (the elevator halls of a building look
alike): the agent calls `Senses.set_floor` when it leaves a car at a floor it trusts.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robot_agent.door_state import (
    CarOccupancy,
    Debounced,
    DoorState,
    car_occupancy,
    debounce,
    read_door,
)
from robot_agent.elevator_geometry import ElevatorGeometry
from robot_agent.errors import SensesError
from robot_agent.floor_maps import FloorMaps
from robot_agent.lidar_sim import simulate_scan
from robot_agent.localiser import Fix, Localiser, LocaliserConfig, check_pose
from robot_agent.scan import UTM_30LX, LaserSpec, points_in_sensor
from robot_agent.se2 import transform_points, wrap_angle
from robot_agent.survey import FloorScene

__all__ = ["DoorView", "DoorWatcher", "Lidar", "Percept", "Senses", "door_in_view"]

FloatArray = NDArray[np.float64]


class Lidar:
    """The simulated laser of one robot: ranges ``(L,)`` with the laser's noise, its own
    random stream (`seed`, one per robot)."""

    def __init__(self, maps: FloorMaps, *, seed: int, spec: LaserSpec = UTM_30LX) -> None:
        self.maps = maps
        self.spec = spec
        self._rng = np.random.default_rng(seed)

    def scan(
        self,
        floor: str,
        true_pose: FloatArray,
        door_fractions: Mapping[str, float] | None = None,
        people: FloatArray | None = None,
    ) -> FloatArray:
        """One scan from `true_pose` ``(3,)`` (map frame) on `floor`. `door_fractions`: open
        fraction (0..1) per elevator id (missing: closed; an elevator of the site that does
        not serve this floor is ignored); `people`: circles ``(C, 3)`` (x, y, radius)."""
        scene = self.maps.scene(floor)
        pose = check_pose(true_pose, "the true pose")
        fractions = _door_fractions(door_fractions or {}, scene, self.maps)
        circles = _people(people)
        return simulate_scan(
            scene.world, pose, self.spec, door_fractions=fractions, people=circles, rng=self._rng
        )


@dataclass(frozen=True)
class DoorView:
    """One elevator's door as one scan shows it.

    ``state``: this scan's reading (the detector's four levels); ``debounced``: the state read
    on `frames` scans in a row, the latest such (None until then); ``open``: fully open on the
    last `frames` scans, this one included: slow to say open, at once not open when a door
    starts to close (``debounced`` still says open then). The robot drives in or out only
    while ``open``. ``crowded``: people (or a robot) inside
    the car, seen through the fully open door or from inside the car; ``inside``: seen from
    inside the car (else from the hall).
    """

    elevator_id: str
    inside: bool
    state: DoorState
    debounced: DoorState | None
    open: bool
    crowded: bool
    counts: NDArray[np.int64]  # points per door rectangle (3,)

    @property
    def ajar(self) -> bool | None:
        """What the ride procedure is told of the door (`procedure.Seen.door_open`): open at
        least two thirds (True), closed (False), in between or not yet debounced (None)."""
        if self.debounced in (DoorState.TWO_THIRDS_OPEN, DoorState.OPEN):
            return True
        return False if self.debounced is DoorState.CLOSED else None


class DoorWatcher:
    """One elevator's door (module docstring); `update` once per scan, in the map frame."""

    def __init__(
        self,
        elevator: ElevatorGeometry,
        *,
        inside: bool = False,
        frames: int = 3,
        min_points: int = 2,
        crowd_points: int = 3,
    ) -> None:
        if frames < 1 or min_points < 1 or crowd_points < 1:
            raise SensesError("frames, min_points and crowd_points must be at least 1")
        self.elevator = elevator
        self.inside = inside
        self.frames, self.min_points, self.crowd_points = frames, min_points, crowd_points
        self._filter = Debounced()

    def update(self, points_in_map: FloatArray) -> DoorView:
        points = np.asarray(points_in_map, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 2:
            raise SensesError(f"scan points must have shape (N, 2), got {points.shape}")
        reading = read_door(points, self.elevator, min_points=self.min_points)
        self._filter = debounce(self._filter, reading.state, frames=self.frames)
        debounced = self._filter.reported
        is_open = self._filter.candidate is DoorState.OPEN and self._filter.streak >= self.frames
        # from inside, the car is in view whatever the door does; from the hall, only through
        # the fully open door (car_occupancy says unknown otherwise)
        seen = DoorState.OPEN if self.inside or is_open else None
        occupancy = car_occupancy(points, self.elevator, seen, min_points=self.crowd_points)
        return DoorView(
            elevator_id=self.elevator.elevator_id,
            inside=self.inside,
            state=reading.state,
            debounced=debounced,
            open=is_open,
            crowded=occupancy.occupancy is CarOccupancy.CROWDED,
            counts=reading.counts,
        )


@dataclass(frozen=True)
class Percept:
    """What the robot perceives after one scan: its pose estimate ``(3,)`` on `floor` (the
    floor it believes it is on), whether to trust it, how it was fixed, the door of the
    elevator it is at or in (None: at none, the door not in view, or the pose not trusted),
    and the scan's ranges ``(L,)``."""

    pose_estimate: FloatArray
    pose_ok: bool
    fix: Fix
    floor: str
    door: DoorView | None
    ranges: FloatArray


class Senses:
    """One simulated robot's senses (module docstring), starting at `pose` ``(3,)`` on `floor`.

    The door watched is that of the elevator whose car holds the pose estimate, else whose
    outside waypoint is within `near_m` of it; its door must be in the laser's field of view
    (`door_in_view`). The watcher's debounce starts afresh when the elevator watched, or the
    side it is seen from, changes.
    """

    def __init__(
        self,
        maps: FloorMaps,
        *,
        floor: str,
        pose: FloatArray,
        seed: int,
        spec: LaserSpec = UTM_30LX,
        config: LocaliserConfig = LocaliserConfig(),  # noqa: B008 (frozen)
        near_m: float = 0.5,
        frames: int = 3,
    ) -> None:
        self.maps = maps
        self.lidar = Lidar(maps, seed=seed, spec=spec)
        self.localiser = Localiser(maps, floor=floor, pose=pose, spec=spec, config=config)
        self.near_m, self.frames = near_m, frames
        self._watcher: DoorWatcher | None = None

    def set_floor(self, floor: str, pose: FloatArray) -> None:
        """The robot is now on `floor` at `pose` (after leaving a car there)."""
        self.localiser.set_floor(floor, pose)
        self._watcher = None

    def step(
        self,
        *,
        true_pose: FloatArray,
        floor: str,
        odometry: FloatArray,
        door_fractions: Mapping[str, float] | None = None,
        people: FloatArray | None = None,
    ) -> Percept:
        """One scan: simulate it at the truth, localise it from the odometry prediction,
        read the door (arguments as `Lidar.scan`; `odometry` as `Localiser.predict`). Bad
        input raises `SensesError` before anything changes."""
        increment = check_pose(odometry, "the odometry increment")  # before any change
        ranges = self.lidar.scan(floor, true_pose, door_fractions, people)
        loc = self.localiser
        loc.predict(increment)
        fix = loc.correct(ranges)
        door = None
        if loc.ok:
            points = transform_points(loc.pose, points_in_sensor(ranges, self.lidar.spec))
            door = self._door(self.maps.scene(loc.floor), loc.pose, points)
        else:
            self._watcher = None
        return Percept(loc.pose.copy(), loc.ok, fix, loc.floor, door, ranges)

    def _door(self, scene: FloorScene, pose: FloatArray, points: FloatArray) -> DoorView | None:
        watched = _watched(scene, pose, self.near_m)
        if watched is None or not door_in_view(watched[0], pose, self.lidar.spec):
            self._watcher = None
            return None
        elevator, inside = watched
        w = self._watcher
        if w is None or w.elevator.elevator_id != elevator.elevator_id or w.inside != inside:
            w = self._watcher = DoorWatcher(elevator, inside=inside, frames=self.frames)
        return w.update(points)


def door_in_view(elevator: ElevatorGeometry, pose: FloatArray, spec: LaserSpec) -> bool:
    """Whether every corner of the door's rectangles is within the laser's field of view
    from `pose` ``(3,)`` (bearing within the beams' span, range within ``range_max``)."""
    corners = elevator.door_rectangles.corners().reshape(-1, 2) - pose[:2]
    bearing = wrap_angle(np.arctan2(corners[:, 1], corners[:, 0]) - pose[2])
    last = spec.angle_min + spec.angle_increment * (spec.beams - 1)
    in_span = (bearing >= spec.angle_min) & (bearing <= last)
    return bool(np.all(in_span & (np.hypot(corners[:, 0], corners[:, 1]) < spec.range_max)))


def _watched(
    scene: FloorScene, pose: FloatArray, near_m: float
) -> tuple[ElevatorGeometry, bool] | None:
    """The elevator whose car holds `pose`, else whose outside waypoint is nearest within
    `near_m`; and whether the pose is inside its car."""
    here = pose[None, :2]
    for elevator in scene.elevators:
        if elevator.car.inside_any(here)[0]:
            return elevator, True
    near = [(float(np.hypot(*(e.outside - pose[:2]))), e) for e in scene.elevators]
    close = [(d, e) for d, e in near if d <= near_m]
    return (min(close, key=lambda c: c[0])[1], False) if close else None


def _door_fractions(
    fractions: Mapping[str, float], scene: FloorScene, maps: FloorMaps
) -> dict[str, float]:
    on_floor = {e.elevator_id for e in scene.elevators}
    known = {e.id for e in maps.site.elevators}
    checked: dict[str, float] = {}
    for elevator_id, value in fractions.items():
        if elevator_id not in known:
            raise SensesError(
                f"door fraction of an unknown elevator {elevator_id!r} (site elevators: "
                f"{', '.join(sorted(known))})"
            )
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SensesError(f"elevator {elevator_id}: door fraction {value!r} is not a number")
        if not 0.0 <= value <= 1.0:
            raise SensesError(f"elevator {elevator_id}: door fraction {value} not in [0, 1]")
        if elevator_id in on_floor:
            checked[elevator_id] = float(value)
    return checked


def _people(people: FloatArray | None) -> FloatArray | None:
    if people is None:
        return None
    try:
        circles = np.asarray(people, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise SensesError(f"people must be numbers (C, 3): {exc}") from exc
    if circles.ndim != 2 or circles.shape[1] != 3:
        raise SensesError(f"people must have shape (C, 3) (x, y, radius), got {circles.shape}")
    if not np.isfinite(circles).all() or not (circles[:, 2] > 0).all():
        raise SensesError("people must be finite, with positive radii")
    return circles
