"""Relocalisation within a floor: recover a pose from hypotheses when the localiser is lost.

When `robot_agent.icp.localise` is lost, or after an elevator's door opens at a floor (the
robot then knows it is at the elevator's inside waypoint, but not whether the pose it carried
is still right), tracking from the last pose is not enough. `relocalise` tries a set of
hypotheses, in this order:

1. the prior, when given (the inside waypoint's pose after a ride);
2. a coarse grid of poses around the last good pose (or the prior): every `step_m` within
   `radius_m`, headings every `heading_step_rad` within `heading_span_rad`.

Every hypothesis is ranked by a cheap score (the fraction of `screen_points` scan points
within `screen_gate_m` of a map point, all hypotheses in one vectorised lookup); the prior and
the `candidates` best are refined by ICP (the robot's configuration) and scored by their
matched fraction minus their see-through fraction (`robot_agent.consistency`). The best is
accepted only when its ICP result is trusted and it **wins clearly**: its score beats that of
every distinct pose among the refined ones (farther than `distinct_m` or `distinct_rad`),
trusted or not, by `min_margin`. Along a corridor, a pose 1 to 3 m off fits about as well as
the right one; the see-through fraction and the margin are what keep it from being accepted.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from robot_agent.consistency import see_through_fraction
from robot_agent.errors import ScanError
from robot_agent.icp import IcpConfig, IcpResult, localise
from robot_agent.nearest import NearestPointGrid
from robot_agent.se2 import wrap_angle

__all__ = ["RelocaliseConfig", "RelocaliseResult", "relocalise"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RelocaliseConfig:
    radius_m: float = 3.0  # the coarse grid spans +- this around the last good pose ...
    step_m: float = 0.4  # ... at this spacing
    heading_span_rad: float = np.deg2rad(30.0)  # headings within +- this ...
    heading_step_rad: float = np.deg2rad(10.0)  # ... at this spacing
    screen_points: int = 120  # scan points that rank the hypotheses
    screen_gate_m: float = 0.15
    candidates: int = 12  # the best-ranked hypotheses refined by ICP
    min_margin: float = 0.1  # of score over any distinct refined pose
    distinct_m: float = 0.3
    distinct_rad: float = np.deg2rad(10.0)


@dataclass(frozen=True)
class RelocaliseResult:
    """The accepted pose's ICP result (None when no pose wins clearly), the winner's score and
    the best distinct runner-up's, the hypotheses tried and refined, and the time taken."""

    result: IcpResult | None
    score: float
    runner_up: float
    hypotheses: int
    refined: int
    seconds: float

    @property
    def ok(self) -> bool:
        return self.result is not None

    @property
    def map_from_sensor(self) -> FloatArray | None:
        return None if self.result is None else self.result.map_from_sensor


def relocalise(
    grid: NearestPointGrid,
    points_in_sensor: FloatArray,
    *,
    prior: FloatArray | None = None,
    last_good: FloatArray | None = None,
    config: RelocaliseConfig = RelocaliseConfig(),
    icp: IcpConfig = IcpConfig(),  # noqa: B008 (frozen)
) -> RelocaliseResult:
    """Find the scan's pose ``(3,)`` among hypotheses around `last_good` ``(3,)`` and at
    `prior` ``(3,)`` (at least one of them), accepting only a clear winner (module docstring).
    Raises `ScanError` for malformed input."""
    start = time.perf_counter()
    points = np.asarray(points_in_sensor, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ScanError(f"scan points must have shape (L, 2), got {points.shape}")
    points = points[np.isfinite(points).all(axis=1)]
    anchors = [np.asarray(p, dtype=np.float64) for p in (prior, last_good) if p is not None]
    if not anchors or any(a.shape != (3,) or not np.isfinite(a).all() for a in anchors):
        raise ScanError("relocalise needs a finite prior or last good pose (3,)")
    centre = anchors[-1]  # the last good pose, else the prior
    hypotheses = _coarse_grid(centre, config)  # (H, 3)
    ranked = np.argsort(-_screen(grid, points, hypotheses, config), kind="stable")
    tried = list(hypotheses[ranked[: config.candidates]])
    if prior is not None:
        tried.insert(0, anchors[0])
    scan = np.ascontiguousarray(points).view(np.complex128)[:, 0]
    icp = replace(icp, prior_sigma_m=None)  # a hypothesis is no prior: degenerate is lost
    results = [localise(grid, points, guess, icp) for guess in tried]
    scores = np.array([_score(grid, scan, r) for r in results])
    best = int(np.argmax(scores))
    winner = results[best].map_from_sensor
    poses = np.array([r.map_from_sensor for r in results])  # (C, 3)
    distinct = (np.hypot(*(poses[:, :2] - winner[:2]).T) > config.distinct_m) | (
        np.abs(wrap_angle(poses[:, 2] - winner[2])) > config.distinct_rad
    )
    runner_up = float(scores[distinct].max()) if distinct.any() else -1.0
    clear = results[best].ok and scores[best] - runner_up >= config.min_margin
    return RelocaliseResult(
        result=results[best] if clear else None,
        score=float(scores[best]),
        runner_up=runner_up,
        hypotheses=hypotheses.shape[0] + (prior is not None),
        refined=len(results),
        seconds=time.perf_counter() - start,
    )


def _coarse_grid(centre: FloatArray, config: RelocaliseConfig) -> FloatArray:
    """Poses ``(H, 3)`` every `step_m` within `radius_m` of `centre` ``(3,)`` and headings
    every `heading_step_rad` within `heading_span_rad` of its heading."""
    offsets = np.arange(-config.radius_m, config.radius_m + 1e-9, config.step_m)
    turns = np.arange(
        -config.heading_span_rad, config.heading_span_rad + 1e-9, config.heading_step_rad
    )
    dx, dy, dt = np.meshgrid(offsets, offsets, turns, indexing="ij")
    inside = np.hypot(dx, dy) <= config.radius_m + 1e-9
    return centre + np.column_stack((dx[inside], dy[inside], dt[inside]))


def _screen(
    grid: NearestPointGrid, points: FloatArray, hypotheses: FloatArray, config: RelocaliseConfig
) -> FloatArray:
    """Per hypothesis ``(H,)``: the fraction of up to `screen_points` scan points ``(L, 2)``
    within `screen_gate_m` of a map point when the sensor is there (one lookup for all)."""
    if points.shape[0] == 0:
        return np.zeros(hypotheses.shape[0])
    sample = points[:: max(1, points.shape[0] // config.screen_points)]
    sample_c = sample[:, 0] + 1j * sample[:, 1]  # (S,)
    rot = np.exp(1j * hypotheses[:, 2])  # (H,)
    trans = hypotheses[:, 0] + 1j * hypotheses[:, 1]
    placed = (rot[:, None] * sample_c[None, :] + trans[:, None]).reshape(-1)  # (H * S,)
    _, _, distance = grid.closest(placed)
    return (distance.reshape(hypotheses.shape[0], -1) < config.screen_gate_m).mean(axis=1)


def _score(grid: NearestPointGrid, scan: NDArray[np.complex128], result: IcpResult) -> float:
    """Matched fraction minus see-through fraction of an ICP result (0 .. 1; -1 for none)."""
    if result.scan_points == 0 or result.iterations == 0:
        return -1.0
    pose = result.map_from_sensor
    see_through = see_through_fraction(
        grid, scan, complex(np.cos(pose[2]), np.sin(pose[2])), complex(pose[0], pose[1])
    )
    return result.active_points / result.scan_points - see_through
