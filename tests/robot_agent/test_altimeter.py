"""The altimeter: sensors at their data sheets' rates, noise and resolution, seeded; the
filtered displacement over seeded car trips well within half a floor (1.75 m)."""

from __future__ import annotations

import numpy as np
import pytest

from robot_agent.altimeter import (
    BMI088,
    BMP390,
    GRAVITY,
    Barometer,
    Imu,
    Trip,
    VerticalFilter,
    pressure_altitude,
    pressure_at,
    simulate_ride,
)

FLOOR_M = 3.5


@pytest.mark.parametrize("distance_m", [FLOOR_M, 0.0, -FLOOR_M])
def test_the_displacement_error_is_well_below_half_a_floor(distance_m: float) -> None:
    rides = [simulate_ride(np.random.default_rng(seed), distance_m) for seed in range(60)]
    final = np.abs([r.at_door_open_m for r in rides])
    worst = np.array([r.worst_m for r in rides])
    assert np.median(final) < 0.1
    assert final.max() < 0.4 and worst.max() < 0.5  # half a floor is 1.75 m


def test_the_imu_carries_the_trip_between_barometer_readings() -> None:
    # a barometer alone, 5 cm of noise at 25 Hz: its readings scatter by their noise; the
    # filter's height is smoother than that while the car stands still
    rng = np.random.default_rng(4)
    barometer, imu, vertical = Barometer(rng), Imu(rng), VerticalFilter()
    raw, filtered = [], []
    for k in range(1000):
        t = k * 0.01
        vertical.predict(t, imu.poll(t, 0.0) or GRAVITY)
        if (p := barometer.poll(t, 0.0)) is not None:
            vertical.update(t, p)
            raw.append(pressure_altitude(p))
            if t > 5.0:
                filtered.append(vertical.height_m)
    assert np.std(raw) == pytest.approx(BMP390.noise_m, rel=0.3)
    assert np.std(filtered) < np.std(raw) / 2
    assert abs(vertical.speed_mps) < 0.05


def test_sensors_sample_at_their_rates_seeded() -> None:
    def readings(seed: int) -> tuple[list[float], list[float]]:
        rng = np.random.default_rng(seed)
        barometer, imu = Barometer(rng), Imu(rng)
        ts = np.arange(0.0, 1.0, 0.001)
        baro = [r for t in ts if (r := barometer.poll(float(t), 10.0)) is not None]
        acc = [r for t in ts if (r := imu.poll(float(t), 0.0)) is not None]
        return baro, acc

    baro, acc = readings(1)
    assert len(baro) == round(BMP390.rate_hz) and len(acc) == round(BMI088.rate_hz)
    assert readings(1) == (baro, acc) and readings(2) != (baro, acc)
    quanta = np.array(baro) / BMP390.resolution_pa
    assert np.allclose(quanta, np.round(quanta), atol=1e-6)
    assert np.mean(acc) == pytest.approx(GRAVITY, abs=0.1)  # gravity, plus the zero-g offset


def test_the_barometric_formula() -> None:
    assert pressure_at(0.0) == 101_325.0
    assert pressure_at(3.5) == pytest.approx(101_325.0 - 3.5 * 11.99, rel=1e-4)
    for h in (-3.5, 0.0, 10.5, 300.0):
        assert pressure_altitude(pressure_at(h)) == pytest.approx(h, abs=1e-6)


def test_trips() -> None:
    trip = Trip(3.5, start_s=2.0, speed_mps=1.0, accel_mps2=0.8)
    assert trip.duration_s == pytest.approx(3.5 / 1.0 + 1.0 / 0.8)
    assert trip.height(0.0) == 0.0 and trip.height(100.0) == pytest.approx(3.5)
    assert trip.accel(2.1) == 0.8 and trip.accel(4.0) == 0.0 and trip.accel(6.0) == -0.8
    short = Trip(-0.4, accel_mps2=0.8)  # never reaches cruise speed
    assert short.height(short.duration_s) == pytest.approx(-0.4)
    ts = np.linspace(0, short.duration_s, 2001)
    speed = np.gradient([short.height(t) for t in ts], ts)
    assert speed.min() > -1.0 and speed.max() <= 1e-9


def test_displacement_needs_a_reference() -> None:
    vertical = VerticalFilter()
    with pytest.raises(ValueError, match="no barometer reading yet"):
        vertical.mark()
    vertical.update(0.0, pressure_at(0.0))
    with pytest.raises(ValueError, match="call mark"):
        _ = vertical.displacement_m
    with pytest.raises(ValueError, match="before the filter's time"):
        vertical.predict(-1.0, GRAVITY)
