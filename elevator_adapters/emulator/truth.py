"""Ground truth of an emulated car on zenoh, for the robot simulator and for tests.

Key ``sim/<site>/elevators/<elevator_id>/truth`` (`site_model.keys.truth_key`), JSON
``{"t", "floor", "position_m", "door_fraction", "moving", "direction", "load"}`` (``t`` is
simulated seconds since the emulator started, ``load`` the people in the car), at ``rate_hz``
and on every change. Nothing outside
simulation reads it; the broker never does.
"""

from __future__ import annotations

import json
import logging
from typing import Any

from elevator_adapters.emulator.car import Car
from site_model.keys import truth_key

__all__ = ["TruthPublisher", "truth_of"]

log = logging.getLogger(__name__)


def truth_of(car: Car) -> dict[str, Any]:
    return {
        "t": round(car.t, 3),
        "floor": car.level_floor,
        "position_m": round(car.position_m, 4),
        "door_fraction": round(car.door_fraction, 3),
        "moving": car.moving,
        "direction": str(car.direction) if car.direction is not None else None,
        "load": car.load,
    }


class TruthPublisher:
    """Publishes one car's truth; `session` is an open ``zenoh.Session`` or None (keep only)."""

    def __init__(self, session: Any, site: str, elevator_id: str, rate_hz: float = 20.0) -> None:
        self.key = truth_key(site, elevator_id)
        self._publisher = session.declare_publisher(self.key) if session is not None else None
        self._period = 1.0 / rate_hz
        self._last_sent: dict[str, Any] = {}
        self._last_wall = float("-inf")
        self.latest: dict[str, Any] = {}

    def update(self, car: Car, wall_now: float) -> None:
        truth = truth_of(car)
        self.latest = truth
        changed = {k: v for k, v in truth.items() if k != "t"} != {
            k: v for k, v in self._last_sent.items() if k != "t"
        }
        if changed or wall_now - self._last_wall >= self._period:
            self._last_sent, self._last_wall = truth, wall_now
            if self._publisher is not None:
                try:
                    self._publisher.put(json.dumps(truth).encode())
                except Exception as exc:  # zenoh.ZError: the emulator goes on without truth
                    log.warning("%s: cannot publish the ground truth: %s", self.key, exc)

    def close(self) -> None:
        if self._publisher is not None:
            self._publisher.undeclare()
            self._publisher = None
