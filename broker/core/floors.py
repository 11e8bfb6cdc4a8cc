"""Where is the car? Floor estimation from independent evidence, and the arrival predicate.

The paper's add-on device cannot tell the floor, and its robot took the first door opening as
its arrival: 2 of 15 rides ended on the wrong floor. Here each car keeps a belief (a probability
per floor) that is updated by every piece of evidence:

- `Sighting`: a robot waiting in the hall of floor F saw this car's door open: it is at F.
- `Feedback`: the elevator itself reports its floor (cars "with feedback").
- the kinematic model: between the door closing and the next opening, the time elapsed is
  compared with the travel time to each floor (a trapezoidal speed profile plus a start delay),
  weighted by where the car was asked to go. The car's timing is not taken from the site file
  on trust: the belief is joint over floors and a grid of speed factors (0.4x-2.5x) and start
  delays, learnt from verified trips, so a time that fits a wrong floor at the expected speed
  as well as the right floor at another leaves both in doubt; a time nothing explains confirms
  nothing (a uniform share in every likelihood).
- `Displacement`: a robot inside reports its vertical displacement over the trip (barometer,
  IMU), compared with the floors' elevations.

`arrived` is the pure predicate the ride state machine uses: the car is verified at a floor only
when the belief in that floor reaches the threshold. Anything less means `stay_in_car`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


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
_W_ON_PATH, _W_STAY, _W_OTHER = 1.0, 0.1, 0.2
_CERTAIN = 0.999
# the car's timing is not known for sure: a trip is explained jointly with a speed factor
# (speed and acceleration times the site file's, 0.4x to 2.5x) and a start delay (door
# closing to moving, plus the robot's door detection), learnt per car as a belief over this grid
SPEED_FACTORS = tuple(0.4 * (2.5 / 0.4) ** (i / 12) for i in range(13))
DELAYS_S = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0)
_SPEED_PRIOR_LOG_SIGMA = 0.5  # the site file's speed is likely, 0.5x and 2x still plausible
_DELAY_PRIOR_SIGMA_S = 1.0
# a trip time nothing explains (a missed door opening, a long wait with the door closed):
# a uniform share of every likelihood, so no floor is ever confirmed by an unexplained time
_UNEXPLAINED, _UNEXPLAINED_SPAN_S = 0.01, 120.0
_FORGET = 0.01  # per trip, the timing belief drifts back towards its prior (a car may change)
_TINY = 1e-15


class FloorEstimator:
    """The floor belief of one car. Pure: the caller passes every time explicitly.

    The belief is joint over (timing hypothesis, floor): a trip's time says as much about how
    fast the car is as about where it went, and one that fits a wrong floor at the expected
    speed as well as the right floor at another speed leaves both in doubt.
    """

    def __init__(
        self,
        floors: tuple[str, ...],
        elevations: tuple[float, ...],
        *,
        speed: float,
        accel: float,
        start_delay_s: float = 1.5,
        sigma_s: float = 0.5,
        reopen_s: float = 1.0,
    ) -> None:
        self.floors, self.elevations = floors, elevations
        self.speed, self.accel = speed, accel
        self.sigma_s, self.reopen_s = sigma_s, reopen_s
        self.source = "none"
        self.closed_at: float | None = None
        self._index = {f: i for i, f in enumerate(floors)}
        n = len(floors)
        self._hyps = [(si, d) for si in range(len(SPEED_FACTORS)) for d in DELAYS_S]
        weights = [
            math.exp(-0.5 * (math.log(SPEED_FACTORS[si]) / _SPEED_PRIOR_LOG_SIGMA) ** 2)
            * math.exp(-0.5 * ((d - start_delay_s) / _DELAY_PRIOR_SIGMA_S) ** 2)
            for si, d in self._hyps
        ]
        total = sum(weights)
        self._h_prior = [w / total for w in weights]
        # seconds of travel from floor j to k for each speed factor
        self._travel = [
            [
                [
                    travel_time(elevations[k] - elevations[j], speed=speed * f, accel=accel * f)
                    for k in range(n)
                ]
                for j in range(n)
            ]
            for f in SPEED_FACTORS
        ]
        self._joint = [[p / n] * n for p in self._h_prior]  # [hypothesis][floor]
        self._before_trip = self._copy()
        self._h_before = list(self._h_prior)
        self._pending: Displacement | None = None
        # the last trip, while the belief comes from it: (start, elapsed s, floors asked)
        self._trip: tuple[list[list[float]], float, frozenset[str]] | None = None
        # kept over a restart (`broker.core.learnt`): the timing belief after the last verified
        # trip, the trips that taught it, the last verified floor and when; `version` counts
        # their changes, so that a shell saves them when they changed and only then
        self.learnt_timing = list(self._h_prior)
        self.trips_learnt = 0
        self.last_verified: tuple[str, float] | None = None
        self.version = 0

    # -- what it believes ------------------------------------------------------------------
    @property
    def _joint(self) -> list[list[float]]:
        """P(timing hypothesis, floor), ``[hypothesis][floor]``; only ever replaced whole, so
        the floors' marginal is computed once per change (the planner asks every car's floor
        at every assignment)."""
        return self._joint_rows

    @_joint.setter
    def _joint(self, joint: list[list[float]]) -> None:
        self._joint_rows = joint
        self._marginal: dict[str, float] | None = None

    @property
    def belief(self) -> dict[str, float]:
        """The probability of each floor."""
        if self._marginal is None:
            n = len(self.floors)
            marginal = [sum(row[i] for row in self._joint) for i in range(n)]
            self._marginal = dict(zip(self.floors, marginal, strict=True))
        return dict(self._marginal)

    @belief.setter
    def belief(self, belief: dict[str, float]) -> None:
        timing = self.timing()
        self._joint = [[p * belief.get(f, 0.0) for f in self.floors] for p in timing]

    def timing(self) -> list[float]:
        """The probability of each timing hypothesis (`self._hyps`)."""
        return [sum(row) for row in self._joint]

    @property
    def start_delay_s(self) -> float:
        """The expected start delay (for the planner)."""
        return sum(p * d for p, (_, d) in zip(self.timing(), self._hyps, strict=True))

    @property
    def speed_factor(self) -> float:
        """The expected speed factor (geometric mean), 1.0 when the site file is right."""
        timing = self.timing()
        log_f = sum(
            p * math.log(SPEED_FACTORS[si]) for p, (si, _) in zip(timing, self._hyps, strict=True)
        )
        return math.exp(log_f)

    def estimate(self) -> FloorEstimate:
        belief = self.belief
        floor = max(belief, key=belief.__getitem__)
        return FloorEstimate(floor, belief[floor], self.source)

    # -- evidence --------------------------------------------------------------------------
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
        if self.closed_at is not None:
            return
        self.closed_at = now
        belief = list(self.belief.values())
        self._joint = [
            [(1 - _FORGET) * p + _FORGET * prior * b for p, b in zip(row, belief, strict=True)]
            for row, prior in zip(self._joint, self._h_prior, strict=True)
        ]
        self._before_trip = self._copy()
        self._h_before = self.timing()

    def door_opened(self, now: float, *, asked: frozenset[str]) -> FloorEstimate:
        """The door opened again; `asked` are the floors the broker has pressed."""
        if self.closed_at is None:  # it never closed: the car has not moved
            return self.estimate()
        self._trip = (self._before_trip, now - self.closed_at, asked)
        self.closed_at = None
        self._weigh_trip(self._pending)
        self._pending = None
        return self.estimate()

    def learn(self, *, from_floor: str, to_floor: str, elapsed: float) -> None:
        """A trip whose both ends were verified: the timing belief is that of before the trip
        weighed by how well each hypothesis explains it."""
        j, k = self._index[from_floor], self._index[to_floor]
        if j == k:
            return
        weighed = [p * self._likelihood(elapsed, j, k, hi) for hi, p in enumerate(self._h_before)]
        total = sum(weighed)
        if total <= 0.0 or not math.isfinite(total):
            return
        self._h_before = [w / total for w in weighed]  # a next `learn` builds on this one
        self.restore_timing(self._h_before, trips=self.trips_learnt + 1)
        self.version += 1

    def restore_timing(self, timing: list[float], *, trips: int) -> None:
        """Make `timing` (a probability per hypothesis) the learnt timing belief."""
        self._h_before, self.learnt_timing, self.trips_learnt = list(timing), list(timing), trips
        belief = list(self.belief.values())
        self._joint = [[p * b for b in belief] for p in timing]

    def verified(self, floor: str, now: float) -> None:
        """The broker verified the car at `floor` at `now` (a stop began there): what the
        trips taught of the timing so far (given that floor) is what is worth keeping."""
        i = self._index[floor]
        given = [row[i] for row in self._joint]
        total = sum(given)
        if total > 0.0 and math.isfinite(total):
            self.learnt_timing = [p / total for p in given]
        self.last_verified = (floor, now)
        self.version += 1

    # -- the trip --------------------------------------------------------------------------
    def _weigh_trip(self, displacement: Displacement | None) -> None:
        """The belief after the last trip: every (timing, from j, to k) weighed jointly by
        where the car was, where it was asked to go, the time it took and, if measured, how
        far it went up or down."""
        assert self._trip is not None
        start, elapsed, asked = self._trip
        n = len(self.floors)
        prior = [[self._prior(j, k, asked) for k in range(n)] for j in range(n)]
        if displacement is not None:
            z = self.elevations
            for j in range(n):
                for k in range(n):
                    miss = (z[k] - z[j] - displacement.metres) / displacement.sigma_m
                    prior[j][k] *= math.exp(-0.5 * miss * miss)
        stay = [self._stay_likelihood(elapsed)] * n
        posterior = []
        for hi, row in enumerate(start):
            out = [0.0] * n
            for j, p_j in enumerate(row):
                if p_j < _TINY:
                    continue
                lik = self._likelihoods(elapsed, j, hi)
                lik[j] = stay[j]
                pj_prior = prior[j]
                for k in range(n):
                    out[k] += p_j * pj_prior[k] * lik[k]
            posterior.append(out)
        total = sum(sum(row) for row in posterior)
        if total <= 0.0 or not math.isfinite(total):  # nothing explains it: keep what we knew
            self._joint = [list(row) for row in start]
            return
        self._joint = [[p / total for p in row] for row in posterior]
        self.source = "kinematic" if displacement is None else "displacement"

    def _prior(self, j: int, k: int, asked: frozenset[str]) -> float:
        if j == k:  # re-opening without moving: expected if its own floor was pressed
            return _W_ON_PATH if self.floors[j] in asked else _W_STAY
        for floor in asked:
            a = self._index.get(floor)
            if a is not None and a != j and min(j, a) <= k <= max(j, a):
                return _W_ON_PATH
        return _W_OTHER

    def _likelihoods(self, elapsed: float, j: int, hi: int) -> list[float]:
        si, delay = self._hyps[hi]
        travel = self._travel[si][j]
        floor = _UNEXPLAINED / _UNEXPLAINED_SPAN_S
        out = []
        for t in travel:
            expected = delay + t
            sigma = self.sigma_s + 0.03 * expected
            z = (elapsed - expected) / sigma
            out.append((1 - _UNEXPLAINED) * _gauss(z) / sigma + floor)
        return out

    def _likelihood(self, elapsed: float, j: int, k: int, hi: int) -> float:
        return self._likelihoods(elapsed, j, hi)[k]

    def _stay_likelihood(self, elapsed: float) -> float:
        z = (elapsed - self.reopen_s) / (self.sigma_s + 0.5)
        floor = _UNEXPLAINED / _UNEXPLAINED_SPAN_S
        return (1 - _UNEXPLAINED) * _gauss(z) / (self.sigma_s + 0.5) + floor

    def _set_certain(self, floor: str, source: str) -> None:
        timing = self.timing()
        if self._trip is not None:  # it ends the trip just weighed: its timing given `floor`
            i = self._index[floor]
            given = [row[i] for row in self._joint]
            total = sum(given)
            if total > 0.0:
                timing = [p / total for p in given]
        rest = (1.0 - _CERTAIN) / max(1, len(self.floors) - 1)
        belief = [(_CERTAIN if f == floor else rest) for f in self.floors]
        self._joint = [[p * b for b in belief] for p in timing]
        self.source = source
        self._before_trip = self._copy()
        self._pending, self._trip = None, None
        self.closed_at = None

    def _copy(self) -> list[list[float]]:
        return [list(row) for row in self._joint]


def _gauss(z: float) -> float:
    return math.exp(-0.5 * z * z) * 0.3989422804014327
