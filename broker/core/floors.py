"""Where is the car? Floor estimation from independent evidence, and the arrival predicate.

The paper's add-on device cannot tell the floor, and its robot took the first door opening as
its arrival: 2 of 15 rides ended on the wrong floor. Here each car keeps a belief (a probability
per floor) that is updated by every piece of evidence:

- `Sighting`: a robot waiting in the hall of floor F saw this car's door open: it is at F.
- `Feedback`: the elevator itself reports its floor (cars "with feedback").
- the kinematic model: between the door closing and the next opening, the time elapsed is
  compared with the travel time to each floor (a trapezoidal speed profile plus a start delay and
  a spread learned per car from verified trips), weighted by where the car was asked to go.
- `Displacement`: a robot inside reports its vertical displacement over the trip (barometer,
  IMU), compared with the floors' elevations.

`arrived` is the pure predicate the ride state machine uses: the car is verified at a floor only
when the belief in that floor reaches the threshold. Anything less means `stay_in_car`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class FloorEstimate:
    value: str | None
    confidence: float
    source: str


@dataclass(frozen=True, slots=True)
class Sighting:
    floor: str


@dataclass(frozen=True, slots=True)
class Feedback:
    floor: str


@dataclass(frozen=True, slots=True)
class Displacement:
    metres: float
    sigma_m: float = 0.3


Evidence = Sighting | Feedback | Displacement


def travel_time(distance_m: float, *, speed: float, accel: float) -> float:
    """Seconds to travel `distance_m` from rest to rest with a trapezoidal speed profile."""
    d = abs(distance_m)
    if d == 0.0:
        return 0.0
    if d >= speed * speed / accel:
        return d / speed + speed / accel
    return 2.0 * math.sqrt(d / accel)


def arrived(estimate: FloorEstimate, target: str, *, threshold: float) -> bool:
    """The arrival predicate: the car is verified at `target` with enough confidence."""
    return estimate.value == target and estimate.confidence >= threshold


# prior weight of where the car goes next, from floor j: to a floor it was asked for or on the
# way there (or staying at j when j itself was pressed: the door re-opens); staying at j
# otherwise (someone held the door); anywhere else (calls the broker does not know)
_W_ON_PATH, _W_STAY, _W_OTHER = 1.0, 0.1, 0.02
_CERTAIN = 0.999


@dataclass(slots=True)
class FloorEstimator:
    """The floor belief of one car. Pure: the caller passes every time explicitly."""

    floors: tuple[str, ...]
    elevations: tuple[float, ...]
    speed: float
    accel: float
    start_delay_s: float = 1.5
    sigma_s: float = 0.8
    reopen_s: float = 1.0
    belief: dict[str, float] = field(default_factory=dict)
    source: str = "none"
    closed_at: float | None = None
    _before_trip: dict[str, float] = field(default_factory=dict)
    _pending: Displacement | None = None
    # the last trip, while the belief comes from it: (start belief, elapsed s, floors asked)
    _trip: tuple[dict[str, float], float, frozenset[str]] | None = None
    _learned: int = 0

    def __post_init__(self) -> None:
        if not self.belief:
            self.belief = {f: 1.0 / len(self.floors) for f in self.floors}

    def estimate(self) -> FloorEstimate:
        floor = max(self.belief, key=self.belief.__getitem__)
        return FloorEstimate(floor, self.belief[floor], self.source)

    def observe(self, evidence: Evidence) -> FloorEstimate:
        match evidence:
            case Sighting(floor) | Feedback(floor):
                self._set_certain(
                    floor, "sighting" if isinstance(evidence, Sighting) else "adapter"
                )
            case Displacement():
                if self.closed_at is not None:  # the trip is not over: weigh it at the stop
                    self._pending = evidence
                elif self._trip is not None:  # about the trip that just ended: weigh it again
                    self._weigh_trip(evidence)
                # else: a certain observation came since; the displacement is of no trip now
        return self.estimate()

    def door_closed(self, now: float) -> None:
        """The door closed: the car may leave. The trip starts from the current belief."""
        if self.closed_at is None:
            self.closed_at = now
            self._before_trip = dict(self.belief)

    def door_opened(self, now: float, *, asked: frozenset[str]) -> FloorEstimate:
        """The door opened again; `asked` are the floors the broker has pressed."""
        if self.closed_at is None:  # it never closed: the car has not moved
            return self.estimate()
        self._trip = (dict(self._before_trip), now - self.closed_at, asked)
        self.closed_at = None
        self._weigh_trip(self._pending)
        self._pending = None
        return self.estimate()

    def _weigh_trip(self, displacement: Displacement | None) -> None:
        """The belief after the last trip: every (from j, to k) pair weighed jointly by where
        the car was, where it was asked to go, the time it took and, if measured, how far it
        went up or down."""
        assert self._trip is not None
        start, elapsed, asked = self._trip
        index = {f: i for i, f in enumerate(self.floors)}
        posterior: dict[str, float] = {}
        for k in self.floors:
            total = 0.0
            for j, p_j in start.items():
                if p_j < 1e-12:
                    continue
                weight = p_j * self._prior(index[j], index[k], asked, index)
                weight *= self._likelihood(elapsed, index[j], index[k])
                if displacement is not None:
                    rise = self.elevations[index[k]] - self.elevations[index[j]]
                    weight *= math.exp(
                        -0.5 * ((rise - displacement.metres) / displacement.sigma_m) ** 2
                    )
                total += weight
            posterior[k] = total
        self._normalise(posterior, fallback=start)
        self.source = "kinematic" if displacement is None else "displacement"

    def learn(self, *, from_floor: str, to_floor: str, elapsed: float) -> None:
        """Refine start delay and spread from a trip whose both ends were verified."""
        i, k = self.floors.index(from_floor), self.floors.index(to_floor)
        if i == k:
            return
        residual = elapsed - travel_time(
            self.elevations[k] - self.elevations[i], speed=self.speed, accel=self.accel
        )
        alpha = 0.3 if self._learned < 5 else 0.1
        # a trip much longer than expected waited somewhere (a hall call, a held door): clip it
        error = max(-3 * self.sigma_s, min(3 * self.sigma_s, residual - self.start_delay_s))
        self.start_delay_s += alpha * error
        self.sigma_s = max(0.25, math.sqrt((1 - alpha) * self.sigma_s**2 + alpha * error * error))
        self._learned += 1

    def _prior(self, j: int, k: int, asked: frozenset[str], index: dict[str, int]) -> float:
        if j == k:  # re-opening without moving: expected if its own floor was pressed
            return _W_ON_PATH if self.floors[j] in asked else _W_STAY
        for floor in asked:
            a = index.get(floor)
            if a is not None and a != j and min(j, a) <= k <= max(j, a):
                return _W_ON_PATH
        return _W_OTHER

    def _likelihood(self, elapsed: float, j: int, k: int) -> float:
        if j == k:
            expected, sigma = self.reopen_s, self.sigma_s
        else:
            distance = self.elevations[k] - self.elevations[j]
            expected = self.start_delay_s + travel_time(
                distance, speed=self.speed, accel=self.accel
            )
            sigma = self.sigma_s + 0.03 * expected
        z = (elapsed - expected) / sigma
        return math.exp(-0.5 * z * z) / sigma

    def _set_certain(self, floor: str, source: str) -> None:
        rest = (1.0 - _CERTAIN) / max(1, len(self.floors) - 1)
        self.belief = {f: (_CERTAIN if f == floor else rest) for f in self.floors}
        self.source = source
        self._before_trip = dict(self.belief)
        self._pending, self._trip = None, None
        self.closed_at = None

    def _normalise(self, posterior: dict[str, float], *, fallback: dict[str, float]) -> None:
        total = sum(posterior.values())
        if total <= 0.0 or not math.isfinite(total):  # nothing explains it: keep what we knew
            self.belief = dict(fallback)
            return
        self.belief = {f: p / total for f, p in posterior.items()}
