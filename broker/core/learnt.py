"""What a car's floor estimator learnt, kept over a broker restart.

A restarted broker that starts every car from nothing pays probes (`stay_in_car`) until the
cars' timing is learnt again (issue 8: 3 to 5 extra stops in the next rides). Two things are
worth keeping, and both are plain data here, with no I/O:

- `learnt(estimator)`: the timing belief after the last verified trip and how many trips
  taught it, versioned and tied to the car's floors, elevations, nominal timing and grid
  (JSON-able; `restore` takes it back, or says why not: another version, site or grid, or
  damaged data; the estimator is then left as it was);
- the last verified floor and when (`FloorEstimator.last_verified`): `restore_floor` believes
  it strongly but never certainly, and not at all once `FLOOR_STALE_S` old, since the car may
  have moved while the broker was down. The restored belief is chosen so that one trip from
  it can never verify a stop: its time is explained as well by the reverse trip from the
  floor the car would have reached, and `restored_confidence` keeps that doubt above the
  arrival threshold's. The first stop after a restart is verified by fresh evidence (a
  sighting, the adapter's floor, a probe), never by stale knowledge alone.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from broker.core.car import Car
from broker.core.floors import _W_OTHER, DELAYS_S, SPEED_FACTORS, FloorEstimator

__all__ = [
    "FLOOR_STALE_S",
    "MODEL_VERSION",
    "StoredModel",
    "learnt",
    "restore",
    "restore_car",
    "restore_cars",
    "restore_floor",
    "restored_confidence",
]

MODEL_VERSION = 1
FLOOR_STALE_S = 600.0  # a last verified floor older than this says nothing of where the car is


@dataclass(frozen=True, slots=True)
class StoredModel:
    """What a car kept over a restart: `learnt(...)` of its estimator, and its last verified
    floor and when (control time of the restarted broker)."""

    learnt: Mapping[str, Any] | None = None
    floor: str | None = None
    verified_at: float | None = None


def restore_cars(
    cars: Mapping[str, Car], stored: Mapping[str, StoredModel], *, now: float, threshold: float
) -> list[str]:
    """Take back what each car kept; returns why any of it was ignored, one line each."""
    ignored: list[str] = []
    for car_id, model in stored.items():
        car = cars.get(car_id)
        if car is None:
            ignored.append(f"{car_id}: not a car of this site: its model is ignored")
        else:
            ignored += restore_car(car, model, now=now, threshold=threshold)
    return ignored


def restore_car(car: Car, stored: StoredModel, *, now: float, threshold: float) -> list[str]:
    """Take back what `car` kept; returns why any part of it was ignored."""
    e, ignored = car.estimator, []
    if stored.learnt is not None:
        why = restore(e, stored.learnt)
        if why is None:
            car.profile = replace(car.profile, start_delay_s=e.start_delay_s)
        else:
            ignored.append(f"{car.id}: learnt timing ignored: {why}")
    if stored.floor is not None and stored.verified_at is not None:
        age_s = now - stored.verified_at
        why = restore_floor(e, stored.floor, age_s=age_s, threshold=threshold)
        if why is None:
            e.last_verified = (stored.floor, stored.verified_at)
        else:
            ignored.append(f"{car.id}: last verified floor ignored: {why}")
    return ignored


def learnt(e: FloorEstimator) -> dict[str, Any]:
    """What the verified trips taught the estimator, as JSON-able data."""
    return {
        "version": MODEL_VERSION,
        "floors": list(e.floors),
        "elevations": list(e.elevations),
        "speed": e.speed,
        "accel": e.accel,
        "speed_factors": list(SPEED_FACTORS),
        "delays_s": list(DELAYS_S),
        "timing": list(e.learnt_timing),
        "trips": e.trips_learnt,
    }


def restore(e: FloorEstimator, stored: Mapping[str, Any]) -> str | None:
    """Take back a `learnt` of an earlier run: None once restored, else why it was not."""
    why = _check(e, stored)
    if why is not None:
        return why
    timing = [float(p) for p in stored["timing"]]
    total = math.fsum(timing)
    if not math.isclose(total, 1.0, rel_tol=1e-12):  # else kept as is: exactly what was learnt
        timing = [p / total for p in timing]
    e.restore_timing(timing, trips=int(stored["trips"]))
    return None


def restore_floor(e: FloorEstimator, floor: str, *, age_s: float, threshold: float) -> str | None:
    """Believe the car is still at its last verified `floor` (verified `age_s` ago), with
    `restored_confidence`: None once done, else why not (the belief is then left alone)."""
    if floor not in e.floors:
        return f"floor {floor!r} is not one of this car's"
    if not 0.0 <= age_s <= FLOOR_STALE_S:
        return f"floor {floor} verified {age_s:.0f} s ago: stale (limit {FLOOR_STALE_S:.0f} s)"
    n = len(e.floors)
    p = restored_confidence(n, threshold)
    if p <= 1.0 / n:
        return f"with {n} floors a restored floor is no better than no knowledge"
    rest = (1.0 - p) / (n - 1)
    e.belief = {f: (p if f == floor else rest) for f in e.floors}
    e.source = "restored"
    return None


def restored_confidence(n: int, threshold: float) -> float:
    """The belief p in a restored floor j of `n` such that one trip never makes any floor k
    reach `threshold`. With q = (1 - p) / (n - 1) the belief in each other floor, a trip's time
    that j -> k explains is explained as well by the reverse trip k -> j (the same distance
    takes the same time at every timing hypothesis), whose prior is at least `_W_OTHER`;
    another floor i -> k adds at most q to k. So k ends at most at
    (p + q) / (p + q + _W_OTHER q), and p solves that bound = threshold."""
    if n < 2:
        return 1.0
    r, t, w = 1.0 / (n - 1), threshold, _W_OTHER
    return r * ((1 + w) * t - 1) / ((1 - r) - t * (1 - (1 + w) * r))


def _check(e: FloorEstimator, stored: Mapping[str, Any]) -> str | None:
    try:
        if stored.get("version") != MODEL_VERSION:
            return f"unknown model version {stored.get('version')!r}"
        if list(stored["floors"]) != list(e.floors):
            return f"stored for floors {list(stored['floors'])}, this car has {list(e.floors)}"
        same = (
            (stored["elevations"], e.elevations, "elevations"),
            ([stored["speed"], stored["accel"]], (e.speed, e.accel), "speed and acceleration"),
            (stored["speed_factors"], SPEED_FACTORS, "speed factors"),
            (stored["delays_s"], DELAYS_S, "start delays"),
        )
        for theirs, ours, what in same:
            if len(theirs) != len(ours) or not all(
                math.isclose(float(a), b, rel_tol=1e-9, abs_tol=1e-9)
                for a, b in zip(theirs, ours, strict=True)
            ):
                return f"stored for other {what} than this car's"
        timing = [float(p) for p in stored["timing"]]
        if len(timing) != len(SPEED_FACTORS) * len(DELAYS_S):
            return f"{len(timing)} timing hypotheses, not {len(SPEED_FACTORS) * len(DELAYS_S)}"
        if not all(math.isfinite(p) and p >= 0.0 for p in timing) or math.fsum(timing) <= 0.0:
            return "its timing is not a probability"
        if isinstance(stored["trips"], bool) or int(stored["trips"]) < 0:
            return "its trip count is not a count"
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        return f"damaged ({type(exc).__name__}: {exc})"
    return None
