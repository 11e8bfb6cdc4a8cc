"""A 2D LIDAR simulator: rays cast against a floor's walls, elevator doors and people.

The world is the floor's opaque wall segments (glass is not in it: the laser sees through),
each elevator's sliding door as a segment whose closed part follows the door's open fraction
(the emulator's ground truth ``door_fraction``, 0 closed .. 1 open, fed in as a plain
mapping ``elevator_id -> fraction``), and people as circles. The sensor sits at the centre of
an omnidirectional base (no lever arm, no motion during a sweep). Every beam is intersected
with every segment and circle at once: ``(L, S)`` and ``(L, C)`` arrays, no loop over beams.

Noise follows `robot_agent.scan.LaserSpec`: Gaussian range noise of ``sigma_near_m`` up to
``noise_knee_m`` and ``sigma_far_m`` beyond, a fraction of dropped returns (NaN), and ``inf``
where nothing is hit within ``range_max``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robot_agent.elevator_geometry import ElevatorGeometry
from robot_agent.geometry import FloorGeometry
from robot_agent.scan import LaserSpec

__all__ = ["World", "cast_rays", "door_fractions_from_truth", "simulate_scan"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class World:
    """What the laser can hit on one floor: walls ``(S, 2, 2)`` and the elevators' doors."""

    walls: FloatArray
    elevators: Sequence[ElevatorGeometry] = field(default_factory=tuple)

    @classmethod
    def of_floor(cls, geometry: FloorGeometry, elevators: Sequence[ElevatorGeometry]) -> World:
        return cls(walls=geometry.walls, elevators=tuple(elevators))

    def segments(self, door_fractions: Mapping[str, float]) -> FloatArray:
        """Opaque segments ``(S', 2, 2)``: walls plus the closed part of each door.

        A door missing from `door_fractions` is closed.
        """
        doors = [e.door_segment(door_fractions.get(e.elevator_id, 0.0)) for e in self.elevators]
        closed = [d for d in doors if d is not None]
        return np.concatenate((self.walls, np.stack(closed))) if closed else self.walls


def cast_rays(
    origin: FloatArray,
    directions: FloatArray,
    segments: FloatArray,
    circles: FloatArray,
) -> FloatArray:
    """Distance ``(L,)`` along unit `directions` ``(L, 2)`` from `origin` ``(2,)`` to the first
    segment ``(S, 2, 2)`` or circle ``(C, 3)`` (x, y, radius) hit; ``inf`` where none is."""
    d = directions[:, None, :]  # (L, 1, 2)
    a, e = segments[None, :, 0, :], (segments[:, 1, :] - segments[:, 0, :])[None]  # (1, S, 2)
    w = a - origin  # (1, S, 2)
    denom = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]  # cross(d, e), (L, S)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (w[..., 0] * e[..., 1] - w[..., 1] * e[..., 0]) / denom  # along the ray
        t = (w[..., 0] * d[..., 1] - w[..., 1] * d[..., 0]) / denom  # along the segment
    hit = (np.abs(denom) > 1e-12) & (s > 1e-9) & (t >= 0.0) & (t <= 1.0)
    nearest = np.where(hit, s, np.inf).min(axis=1, initial=np.inf)
    if circles.shape[0]:
        oc = origin - circles[None, :, :2]  # (1, C, 2)
        b = (directions[:, None, :] * oc).sum(axis=2)  # (L, C)
        disc = b**2 - ((oc**2).sum(axis=2) - circles[None, :, 2] ** 2)
        with np.errstate(invalid="ignore"):
            s_circle = -b - np.sqrt(disc)
        s_circle = np.where((disc >= 0) & (s_circle > 1e-9), s_circle, np.inf)
        nearest = np.minimum(nearest, s_circle.min(axis=1))
    return nearest


def simulate_scan(
    world: World,
    map_from_sensor: FloatArray,
    spec: LaserSpec,
    *,
    door_fractions: Mapping[str, float] | None = None,
    people: FloatArray | None = None,
    rng: np.random.Generator | None = None,
) -> FloatArray:
    """One scan's ranges ``(L,)`` from the sensor pose ``(3,)``; noise-free when `rng` is None.

    `people`: circles ``(C, 3)`` (x, y, radius) in the map frame.
    """
    circles = np.empty((0, 3)) if people is None else np.asarray(people, dtype=np.float64)
    angles = spec.angles + map_from_sensor[2]
    directions = np.column_stack((np.cos(angles), np.sin(angles)))
    segments = world.segments(door_fractions or {})
    ranges = cast_rays(map_from_sensor[:2], directions, segments, circles)
    if rng is not None:
        sigma = np.where(ranges <= spec.noise_knee_m, spec.sigma_near_m, spec.sigma_far_m)
        finite = np.isfinite(ranges)
        ranges[finite] += rng.normal(0.0, 1.0, int(finite.sum())) * sigma[finite]
        ranges[rng.random(ranges.shape[0]) < spec.dropout_probability] = np.nan
    ranges[(ranges >= spec.range_max) | (ranges < spec.range_min)] = np.inf
    return ranges


def door_fractions_from_truth(
    truths: Mapping[str, bytes | str | Mapping[str, object]], floor: str
) -> dict[str, float]:
    """Door fractions for `simulate_scan` on `floor` from the emulator's ground truth.

    `truths` maps an elevator id to its latest message on ``sim/<site>/elevators/<id>/truth``
    (JSON ``{"t", "floor", "position_m", "door_fraction", "moving"}``, raw or parsed). A car
    at another floor (or moving, or unknown) leaves this floor's door closed. A malformed
    message raises ``ValueError`` naming the elevator.
    """
    fractions: dict[str, float] = {}
    for elevator_id, message in truths.items():
        try:
            truth: dict[str, Any] = (
                json.loads(message) if isinstance(message, bytes | str) else dict(message)
            )
            fraction = float(truth["door_fraction"])
            here = truth["floor"] == floor and not truth.get("moving", False)
        except (ValueError, TypeError, KeyError) as exc:
            raise ValueError(f"elevator {elevator_id}: malformed truth message: {exc}") from exc
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"elevator {elevator_id}: door_fraction {fraction} not in [0, 1]")
        fractions[elevator_id] = fraction if here else 0.0
    return fractions
