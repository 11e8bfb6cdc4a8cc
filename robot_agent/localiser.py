"""One robot's pose on its floor map, scan after scan: predict by odometry, correct by ICP.

Per scan, `Localiser.predict` moves the estimate by the odometry increment and
`Localiser.correct` registers the scan to the floor's map from there (`robot_agent.icp.
localise`, with the door zones of every elevator on the floor left out: a moving door cannot
pull the pose). ICP's pose is trusted only when at least `MATCHED_FRACTION` (90 %) of the
scan's points match the map (`IcpConfig.min_active_fraction`; ICP's own default is 20 %):
along the example's corridor, from a prediction 1.5 to 10 m off (a kidnapped robot), ICP and
relocalisation find poses that pass every other check, the motion prior holding a
degenerate scan where it was or the corner of a half-mapped room resembling the corridor's
end, with 65 to 92 % of the points matched, where the right pose matches all but those of
people and other unmapped things. How the pose was fixed (`Fix`):

- ``icp``: ICP from the prediction is trusted; the estimate is its pose;
- ``relocalised``: ICP was lost, and `robot_agent.relocalise` around the prediction found a
  clear winner;
- ``lost``: neither; the estimate stays the prediction (dead reckoning) and is not trusted
  (`ok` False) until a later scan is localised again;
- ``in_car`` / ``odometry``: the prediction lies in an elevator car. The map's car is poor
  (the survey saw its walls only through the door, from the corridor): measured in the
  example's cars, ICP there fixes the lateral position and the heading within a few mm and
  0.3 degrees (the side walls), but along the car's depth it is biased by 10 to 55 mm
  (facing the closed door, the back wall is behind the laser's blind wedge). So in a car
  the estimate takes ICP's position across the car and its heading, and the odometry's
  position along the car's depth (``in_car``); when ICP is not trusted there it is the
  prediction alone (``odometry``). Both count as trusted: the robot drives about 2 m in
  a straight line and turns on the spot to get there, and the odometry's drift over that
  is a few cm (a few % of the distance, `robot_agent.motion.WheelOdometry`), and none
  while it stands. A car is never relocalised in: two cars look alike from inside.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from robot_agent.errors import SensesError
from robot_agent.floor_maps import FloorMaps
from robot_agent.icp import IcpConfig, IcpResult, localise
from robot_agent.relocalise import RelocaliseConfig, relocalise
from robot_agent.scan import UTM_30LX, LaserSpec, points_in_sensor
from robot_agent.se2 import compose, wrap_angle

__all__ = ["Fix", "Localiser", "LocaliserConfig", "check_pose"]

FloatArray = NDArray[np.float64]


class Fix(StrEnum):
    """How a scan's pose estimate was fixed (module docstring)."""

    ICP = "icp"
    RELOCALISED = "relocalised"
    LOST = "lost"
    IN_CAR = "in_car"
    ODOMETRY = "odometry"


MATCHED_FRACTION = 0.9


@dataclass(frozen=True)
class LocaliserConfig:
    icp: IcpConfig = field(default_factory=lambda: IcpConfig(min_active_fraction=MATCHED_FRACTION))
    relocalise: RelocaliseConfig = field(default_factory=RelocaliseConfig)


class Localiser:
    """The pose estimate ``(3,)`` of one robot on `floor` (module docstring)."""

    def __init__(
        self,
        maps: FloorMaps,
        *,
        floor: str,
        pose: FloatArray,
        spec: LaserSpec = UTM_30LX,
        config: LocaliserConfig = LocaliserConfig(),
    ) -> None:
        self.maps = maps
        self.spec = spec
        self.config = config
        self.counts: Counter[Fix] = Counter()
        self.last: IcpResult | None = None  # the last scan's ICP result, if ICP ran
        self.fix: Fix | None = None
        self.set_floor(floor, pose)

    @property
    def pose(self) -> FloatArray:
        return self._pose

    @property
    def ok(self) -> bool:
        """Whether the estimate is trusted: not lost on the last scan."""
        return self.fix is not Fix.LOST

    @property
    def lost_scans(self) -> int:
        return self.counts[Fix.LOST]

    def set_floor(self, floor: str, pose: FloatArray) -> None:
        """Localise on `floor` from `pose` ``(3,)`` on: a robot that left a car there (the
        floors' maps share one frame, so a hall pose means the same on every floor)."""
        checked = check_pose(pose)
        self.maps.floor(floor)  # unknown floor: SensesError; the map is made now if not yet
        self.floor, self._pose = floor, checked

    def predict(self, odometry: FloatArray) -> FloatArray:
        """Move the estimate by an odometry increment ``(3,)`` in the robot's frame (dx
        forward, dy left, dtheta): ``pose = compose(pose, odometry)``."""
        self._pose = compose(self._pose, check_pose(odometry, "the odometry increment"))
        return self._pose

    def correct(self, ranges: FloatArray) -> Fix:
        """Correct the prediction with one scan's ranges ``(L,)`` (`ScanError` if malformed)."""
        floor = self.maps.floor(self.floor)
        points = points_in_sensor(ranges, self.spec)
        predicted = self._pose
        cars = [e for e in floor.scene.elevators if e.car.inside_any(predicted[None, :2])[0]]
        ignore = [e.door_zone for e in floor.scene.elevators]
        result = localise(floor.grid, points, predicted, self.config.icp, ignore=ignore)
        self.last = result
        if cars:
            fix = Fix.ODOMETRY
            if result.ok:  # across the car and heading from ICP, along it from odometry
                u = cars[0].u
                icp_xy = result.map_from_sensor[:2]
                xy = icp_xy + u * float(u @ (predicted[:2] - icp_xy))
                self._pose = np.array([xy[0], xy[1], result.map_from_sensor[2]])
                fix = Fix.IN_CAR
        elif result.ok:
            self._pose, fix = result.map_from_sensor.copy(), Fix.ICP
        else:
            found = relocalise(
                floor.grid,
                points,
                last_good=predicted,
                config=self.config.relocalise,
                icp=self.config.icp,
            )
            fix = Fix.LOST
            if found.result is not None:
                self._pose, fix = found.result.map_from_sensor.copy(), Fix.RELOCALISED
        self._pose[2] = wrap_angle(float(self._pose[2]))
        self.fix = fix
        self.counts[fix] += 1
        return fix


def check_pose(value: object, what: str = "the pose") -> FloatArray:
    """`value` as a pose ``(3,)`` of finite numbers, else `SensesError` naming `what`."""
    try:
        pose = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise SensesError(f"{what} must be 3 numbers (x, y, theta): {exc}") from exc
    if pose.shape != (3,) or not np.isfinite(pose).all():
        raise SensesError(f"{what} must be 3 finite numbers (x, y, theta), got {value!r}")
    return pose
