"""What a car's floor estimator keeps over a restart (`broker.core.learnt`): the round trip,
the data that is refused, and the first stop after a restart, never verified on stale
knowledge alone."""

from __future__ import annotations

import itertools
import json

import pytest

from broker.core.floors import FloorEstimator, arrived, travel_time
from broker.core.learnt import (
    FLOOR_STALE_S,
    MODEL_VERSION,
    StoredModel,
    learnt,
    restore,
    restore_floor,
    restored_confidence,
)

from .test_floors import ELEVATIONS, FLOORS, calibrated, estimator, trip

THRESHOLD = 0.99


def through_json(data: dict) -> dict:
    return json.loads(json.dumps(data))


@pytest.mark.parametrize(("speed_factor", "delay_s"), [(1.0, 1.5), (0.6, 2.5), (1.8, 1.0)])
def test_round_trip_gives_back_the_learnt_timing(speed_factor, delay_s) -> None:
    taught = calibrated(speed_factor, delay_s)
    fresh = estimator()
    assert restore(fresh, through_json(learnt(taught))) is None
    assert learnt(fresh) == learnt(taught)
    assert fresh.trips_learnt == taught.trips_learnt == 20
    assert fresh.speed_factor == pytest.approx(taught.speed_factor, rel=1e-9)
    assert fresh.start_delay_s == pytest.approx(taught.start_delay_s, rel=1e-9)
    assert fresh.version == 0  # restoring is not a change worth saving again


def test_learning_and_verifying_count_as_changes() -> None:
    e = estimator()
    e.learn(from_floor="0", to_floor="1", elapsed=1.5 + travel_time(3.5, speed=1, accel=0.8))
    assert (e.version, e.trips_learnt) == (1, 1)
    e.verified("1", 12.0)
    assert (e.version, e.last_verified) == (2, ("1", 12.0))
    e.learn(from_floor="1", to_floor="1", elapsed=1.0)  # no trip: nothing learnt
    assert e.version == 2


def _other(**changes) -> dict:
    data = through_json(learnt(calibrated(0.6, 2.5)))
    data.update(changes)
    return data


@pytest.mark.parametrize(
    ("stored", "reason"),
    [
        (_other(version=MODEL_VERSION + 1), "unknown model version"),
        (_other(version=None), "unknown model version"),
        (_other(floors=["0", "1", "2", "3", "4"]), "stored for floors"),
        (_other(elevations=[-3.0, 0.0, 3.5, 7.0, 10.5]), "other elevations"),
        (_other(speed=1.6), "other speed and acceleration"),
        (_other(delays_s=[0.5, 1.0]), "other start delays"),
        (_other(timing=[1.0] * 10), "timing hypotheses"),
        (_other(timing=[float("nan")] * 91), "not a probability"),
        (_other(timing=[-1.0] * 91), "not a probability"),
        (_other(timing=[0.0] * 91), "not a probability"),
        (_other(trips=-3), "not a count"),
        (_other(trips="many"), "damaged"),
        ({k: v for k, v in _other().items() if k != "timing"}, "damaged"),
        ([1, 2, 3], "damaged"),
        ({"version": MODEL_VERSION, "floors": 7}, "damaged"),
    ],
)
def test_another_site_version_or_damaged_data_is_ignored(stored, reason) -> None:
    e = estimator()
    before = learnt(e), e.belief
    why = restore(e, stored)
    assert why is not None and reason in why
    assert (learnt(e), e.belief) == before


def test_a_restored_floor_is_strong_but_not_certain() -> None:
    e = estimator()
    assert restore_floor(e, "2", age_s=30.0, threshold=THRESHOLD) is None
    estimate = e.estimate()
    assert (estimate.value, estimate.source) == ("2", "restored")
    assert 1 / len(FLOORS) < 0.5 < estimate.confidence < THRESHOLD
    assert not any(arrived(estimate, f, threshold=THRESHOLD) for f in FLOORS)


@pytest.mark.parametrize(
    ("floor", "age_s", "reason"),
    [("7", 1.0, "not one of"), ("2", FLOOR_STALE_S + 1, "stale"), ("2", -5.0, "stale")],
)
def test_a_stale_or_foreign_floor_is_ignored(floor, age_s, reason) -> None:
    e = estimator()
    why = restore_floor(e, floor, age_s=age_s, threshold=THRESHOLD)
    assert why is not None and reason in why
    assert e.estimate().confidence == pytest.approx(1 / len(FLOORS))


@pytest.mark.parametrize("n", [2, 3, 5, 8, 20, 40])
def test_the_restored_confidence_beats_no_knowledge_and_stays_below_the_threshold(n) -> None:
    p = restored_confidence(n, THRESHOLD)
    assert 1 / n < p < THRESHOLD


def _restarted(taught: FloorEstimator, floor: str) -> FloorEstimator:
    e = estimator()
    assert restore(e, through_json(learnt(taught))) is None
    assert restore_floor(e, floor, age_s=60.0, threshold=THRESHOLD) is None
    return e


@pytest.mark.parametrize(("speed_factor", "delay_s"), [(1.0, 1.5), (0.6, 2.5), (1.8, 1.0)])
def test_the_first_stop_after_a_restart_is_never_verified_on_stale_knowledge(
    speed_factor, delay_s
) -> None:
    """Every last verified floor j, every trip i -> k the car really makes after the restart
    (it may have moved while the broker was down: i != j), every target pressed, three time
    errors: no stop is verified by its trip from the restored belief, so none on a wrong
    floor; at the target, the probe (the door re-opening at once) then verifies it, in fewer
    probes than a car restarted from nothing."""
    taught = calibrated(speed_factor, delay_s)
    wrong = verified = 0
    probes = {"restored": 0, "cold": 0}
    for j, i, k, target in itertools.product(FLOORS, FLOORS, FLOORS, FLOORS):
        if i == k:
            continue
        rise = ELEVATIONS[FLOORS.index(k)] - ELEVATIONS[FLOORS.index(i)]
        expected = delay_s + travel_time(rise, speed=speed_factor, accel=0.8 * speed_factor)
        for jitter in (-0.3, 0.0, 0.3):
            e = _restarted(taught, j)
            estimate = trip(e, closed=0.0, elapsed=expected + jitter, asked={target})
            wrong += any(arrived(estimate, f, threshold=THRESHOLD) for f in FLOORS if f != k)
            verified += arrived(estimate, target, threshold=THRESHOLD)
            if i == j and k == target and jitter == 0.0:
                cold = estimator()
                trip(cold, closed=0.0, elapsed=expected, asked={target})
                for name, est in (("restored", e), ("cold", cold)):
                    probes[name] += _probes_to_verify(est, target)
    assert (wrong, verified) == (0, 0)
    assert probes["restored"] < probes["cold"], probes


def _probes_to_verify(e: FloorEstimator, target: str) -> int:
    """Probes at the target (the door closes and re-opens at once) until it is verified."""
    for n in range(1, 20):
        estimate = trip(e, closed=100.0 * n, elapsed=1.0, asked={target})
        if arrived(estimate, target, threshold=THRESHOLD):
            return n
    raise AssertionError("never verified")


def test_the_dispatcher_restores_each_car_and_says_what_it_ignored(paper_site) -> None:
    from broker.core.config import DispatchConfig
    from broker.core.dispatcher import Dispatcher

    d = Dispatcher(paper_site, DispatchConfig(), new_id=lambda: "r")
    car_id = next(iter(d.cars))
    car = d.cars[car_id]
    taught = FloorEstimator(
        car.estimator.floors, car.estimator.elevations, speed=car.spec.speed_mps * 0.6,
        accel=car.spec.accel_mps2 * 0.6,
    )  # fmt: skip
    stored = learnt(car.estimator)
    stored["trips"], stored["timing"] = 5, [0.0] * 90 + [1.0]  # the slowest, longest delay
    models = {
        car_id: StoredModel(stored, car.estimator.floors[0], verified_at=90.0),
        "ghost": StoredModel(learnt(taught)),
    }
    ignored = d.restore_models(models, now=100.0)
    assert ignored == ["ghost: not a car of this site: its model is ignored"]
    assert car.estimator.trips_learnt == 5
    assert car.profile.start_delay_s == pytest.approx(4.0)
    assert car.floor.value == car.estimator.floors[0]
    assert car.floor.source == "restored"
    assert car.estimator.last_verified == (car.estimator.floors[0], 90.0)
    stale = d.restore_models({car_id: StoredModel(None, "nowhere", 0.0)}, now=100.0)
    assert stale == [
        f"{car_id}: last verified floor ignored: floor 'nowhere' is not one of this car's"
    ]
