"""A simulated differential-drive base, its wheel odometry, and the controllers that drive it.

- `BaseState.step(v_cmd, w_cmd, dt)`: the base's true motion. Commands are clipped to the
  velocity limits and reached no faster than the acceleration limits (`BaseLimits`, the
  paper's robot: 0.5 m/s, 1.0 rad/s, 0.5 m/s^2, 1.5 rad/s^2); the pose follows the arc of the
  new velocities over ``dt``.
- `WheelOdometry`: what the wheel encoders make of that motion, with seeded noise: each wheel's
  distance is off by a fixed scale error (calibration) and by a random error whose variance
  grows with the distance (``wheel_sigma`` per square root of metre), a few % of the distance
  in all: the localiser's motion prior.
- `PathFollower`: (v, w) from the pose ESTIMATE and a `Path`: pure pursuit along the current
  segment (its look-ahead point never passes the segment's end, so corners are not cut), a
  turn on the spot where a waypoint turns sharply or the robot faces away, speeds that brake
  in time (at 80 % of the base's deceleration) for sharp waypoints and the goal, then the turn
  to the goal heading; ``arrived`` within 0.05 m and 0.05 rad.
- `TurnTo`: the turn on the spot to a heading (the paper's 180 degree turn in the car).
- `into_car`, `out_of_car`: the straight drives through an elevator's door, from the outside
  waypoint to the inside one (1.95 m on the paper's site) and back.

Pure: no clock (``dt`` and poses are passed in), randomness from a passed generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from robot_agent.elevator_geometry import ElevatorGeometry
from robot_agent.planner import Path
from robot_agent.se2 import compose, invert, wrap_angle

__all__ = [
    "PAPER_BASE",
    "BaseLimits",
    "BaseState",
    "Command",
    "FollowerSettings",
    "OdometryNoise",
    "PathFollower",
    "TurnTo",
    "WheelOdometry",
    "into_car",
    "out_of_car",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BaseLimits:
    v_max: float = 0.5  # m/s
    w_max: float = 1.0  # rad/s
    a_max: float = 0.5  # m/s^2
    alpha_max: float = 1.5  # rad/s^2

    def __post_init__(self) -> None:
        for name in ("v_max", "w_max", "a_max", "alpha_max"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"BaseLimits.{name} must be > 0, got {value}")


PAPER_BASE = BaseLimits()


def _towards(current: float, target: float, max_change: float) -> float:
    return current + min(max(target - current, -max_change), max_change)


@dataclass(frozen=True)
class BaseState:
    """The base's true pose (map frame) and velocities."""

    x: float
    y: float
    theta: float
    v: float = 0.0
    w: float = 0.0

    @property
    def pose(self) -> FloatArray:
        return np.array([self.x, self.y, self.theta])

    def step(
        self, v_cmd: float, w_cmd: float, dt: float, limits: BaseLimits = PAPER_BASE
    ) -> BaseState:
        """The state ``dt`` seconds on, the base commanded (v_cmd, w_cmd)."""
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be > 0, got {dt}")
        if not (math.isfinite(v_cmd) and math.isfinite(w_cmd)):
            raise ValueError(f"commands must be finite, got v={v_cmd}, w={w_cmd}")
        v_target = min(max(v_cmd, -limits.v_max), limits.v_max)
        w_target = min(max(w_cmd, -limits.w_max), limits.w_max)
        v = _towards(self.v, v_target, limits.a_max * dt)
        w = _towards(self.w, w_target, limits.alpha_max * dt)
        dtheta = w * dt
        # the arc of (v, w) over dt; its chord at the mean heading
        chord = v * dt * (math.sin(dtheta / 2) / (dtheta / 2) if abs(dtheta) > 1e-9 else 1.0)
        heading = self.theta + dtheta / 2
        return BaseState(
            x=self.x + chord * math.cos(heading),
            y=self.y + chord * math.sin(heading),
            theta=float(wrap_angle(self.theta + dtheta)),
            v=v,
            w=w,
        )


@dataclass(frozen=True)
class OdometryNoise:
    track_m: float = 0.45  # distance between the wheels
    wheel_sigma: float = 0.005  # random error of a wheel's distance, m per sqrt(m)
    scale_sigma: float = 0.002  # spread of each wheel's fixed scale error (its diameter)


@dataclass
class WheelOdometry:
    """The pose the wheels measure (odometry frame, starting at `pose`), seeded by `rng`."""

    pose: FloatArray
    rng: np.random.Generator
    noise: OdometryNoise = OdometryNoise()
    scales: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.pose = np.asarray(self.pose, dtype=np.float64).copy()
        self.scales = 1.0 + self.rng.normal(0.0, self.noise.scale_sigma, 2)

    def update(self, before: BaseState, after: BaseState) -> FloatArray:
        """The measured motion ``before_from_after`` ``(3,)`` of one true step; the odometry
        pose moves by it."""
        true = compose(invert(before.pose), after.pose)
        dtheta = float(true[2])
        chord = float(np.hypot(true[0], true[1]))
        arc = chord * ((dtheta / 2) / math.sin(dtheta / 2) if abs(dtheta) > 1e-9 else 1.0)
        ds = math.copysign(arc, true[0]) if chord > 0 else 0.0
        half = self.noise.track_m / 2
        wheels = np.array([ds - dtheta * half, ds + dtheta * half])  # left, right
        sigma = self.noise.wheel_sigma * np.sqrt(np.abs(wheels))
        measured = wheels * self.scales + self.rng.normal(0.0, 1.0, 2) * sigma
        ds_m = float(measured.mean())
        dtheta_m = float((measured[1] - measured[0]) / self.noise.track_m)
        delta = np.array([ds_m * math.cos(dtheta_m / 2), ds_m * math.sin(dtheta_m / 2), dtheta_m])
        self.pose = compose(self.pose, delta)
        return delta


@dataclass(frozen=True)
class Command:
    v: float
    w: float
    arrived: bool = False


@dataclass(frozen=True)
class FollowerSettings:
    lookahead_m: float = 0.4
    position_tolerance_m: float = 0.05
    heading_tolerance_rad: float = 0.05
    turn_in_place_rad: float = 0.6  # heading error beyond which the robot turns on the spot
    aligned_rad: float = 0.04  # a turn on the spot ends within this of the direction to go
    sharp_corner_rad: float = 0.3  # a waypoint turning more is reached and turned at
    brake_fraction: float = 0.8  # of the base's acceleration limits, for braking profiles
    creep_mps: float = 0.03  # the least speed while driving, so the goal is reached


def _turn_rate(error: float, limits: BaseLimits, settings: FollowerSettings) -> float:
    """A rate towards a heading `error` that can brake to zero at it."""
    rate = math.sqrt(2 * settings.brake_fraction * limits.alpha_max * abs(error))
    return math.copysign(min(limits.w_max, rate, 3.0 * abs(error) + 0.05), error)


class TurnTo:
    """Turn on the spot to `heading` (map frame); ``arrived`` within half the tolerance (the
    base, still turning a little, stops well within it)."""

    def __init__(
        self,
        heading: float,
        limits: BaseLimits = PAPER_BASE,
        settings: FollowerSettings = FollowerSettings(),
    ) -> None:
        self.heading = float(wrap_angle(heading))
        self.limits, self.settings = limits, settings

    def command(self, pose_estimate: FloatArray) -> Command:
        error = float(wrap_angle(self.heading - pose_estimate[2]))
        if abs(error) <= self.settings.heading_tolerance_rad / 2:
            return Command(0.0, 0.0, arrived=True)
        return Command(0.0, _turn_rate(error, self.limits, self.settings))


class PathFollower:
    """(v, w) commands along `path` from pose estimates ``(3,)``, one call per control step."""

    def __init__(
        self,
        path: Path,
        limits: BaseLimits = PAPER_BASE,
        settings: FollowerSettings = FollowerSettings(),
    ) -> None:
        self.path, self.limits, self.settings = path, limits, settings
        w = path.waypoints
        self._seg = np.diff(w, axis=0)  # (K-1, 2)
        self._len = np.hypot(*self._seg.T)
        headings = np.arctan2(self._seg[:, 1], self._seg[:, 0])
        turns = np.abs(wrap_angle(np.diff(headings))) if len(headings) > 1 else np.empty(0)
        # where the robot must (nearly) stop: sharp waypoints, and the goal
        self._stop = np.append(turns > settings.sharp_corner_rad, True)  # per segment end
        self._k = 0
        self._turning = False
        self._final: TurnTo | None = None

    @property
    def segment(self) -> int:
        return self._k

    def command(self, pose_estimate: FloatArray) -> Command:
        s, lim = self.settings, self.limits
        if self._final is not None:
            return self._final.command(pose_estimate)
        p = np.asarray(pose_estimate[:2], dtype=np.float64)
        goal = self.path.waypoints[-1]
        last = len(self._len) - 1
        while True:
            a, d, length = self.path.waypoints[self._k], self._seg[self._k], self._len[self._k]
            u = d / length if length > 0 else np.zeros(2)
            along = float((p - a) @ u)
            remaining = length - along
            if self._k == last:
                break
            switch = s.position_tolerance_m / 2 if self._stop[self._k] else 0.1
            if remaining > switch:
                break
            self._k += 1
        if self._k == last and np.hypot(*(goal - p)) <= s.position_tolerance_m / 2 + 1e-12:
            self._final = TurnTo(self.path.goal_heading, lim, s)
            return Command(0.0, 0.0)  # stop first; the turn follows
        if self._k == last and remaining < 0 and np.hypot(*(goal - p)) <= s.position_tolerance_m:
            self._final = TurnTo(self.path.goal_heading, lim, s)  # passed it, within tolerance
            return Command(0.0, 0.0)
        target = a + u * min(max(along, 0.0) + s.lookahead_m, length)
        if self._k == last and remaining <= s.lookahead_m:
            target = goal
        offset = target - p
        distance = float(np.hypot(*offset))
        alpha = float(wrap_angle(math.atan2(offset[1], offset[0]) - pose_estimate[2]))
        if self._turning or abs(alpha) > s.turn_in_place_rad:
            self._turning = abs(alpha) > s.aligned_rad
            if self._turning:
                return Command(0.0, _turn_rate(alpha, lim, s))
        # distance to the next place to stop at, along the path
        to_stop = max(remaining, 0.0)
        k = self._k
        while not self._stop[k]:
            k += 1
            to_stop += float(self._len[k])
        if self._k == last:
            to_stop = distance
        v = min(lim.v_max, math.sqrt(2 * s.brake_fraction * lim.a_max * to_stop) + s.creep_mps)
        v *= max(math.cos(alpha), 0.0)
        curvature = 2 * math.sin(alpha) / max(distance, 1e-6)
        w = v * curvature
        if abs(w) > lim.w_max:
            v, w = lim.w_max / abs(curvature), math.copysign(lim.w_max, w)
        return Command(v, w)


def into_car(elevator: ElevatorGeometry) -> Path:
    """The straight drive from the outside waypoint to the inside one, facing into the car."""
    heading = math.atan2(elevator.u[1], elevator.u[0])
    return Path(np.stack((elevator.outside, elevator.inside)), heading)


def out_of_car(elevator: ElevatorGeometry) -> Path:
    """The straight drive from the inside waypoint out to the outside one, facing the hall."""
    heading = math.atan2(-elevator.u[1], -elevator.u[0])
    return Path(np.stack((elevator.inside, elevator.outside)), heading)
