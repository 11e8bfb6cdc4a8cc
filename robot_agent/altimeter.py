"""The robot's vertical displacement during a ride: a simulated barometer and IMU, fused.

The broker verifies a car's floor partly from the robot's own height change since the door
closed (``displacement``, docs/api.md). Here both sensors are simulated from the true height
and vertical acceleration of the robot, with the figures of their data sheets, seeded:

- `Barometer` (Bosch **BMP390**, data sheet BST-BMP390-DS002-07, rev. 1.7, March 2021):
  pressure from the height by the ISA barometric formula, plus white noise of the data
  sheet's "indoor navigation" setting (Table 10: ultra-high resolution, pressure x16,
  temperature x2, IIR coefficient 4, ODR 25 Hz, RMS noise 5 cm), an offset drawn once from
  the relative accuracy (+-3 Pa, +-0.25 m, taken as 3 sigma) and a random walk of the offset
  (weather and HVAC drift: **not** a data sheet figure, our assumption of 1 cm per square
  root of second, ten times a weather front's 1 hPa in 3 hours), quantised to the output
  resolution 0.016 Pa.
- `Imu`, the vertical accelerometer (Bosch **BMI088**, data sheet BST-BMI088-DS001, rev. 1.4,
  Table 1): noise density 175 ug/sqrt(Hz) at ODR 100 Hz (bandwidth ODR / 2), a zero-g offset
  drawn once from +-20 mg (taken as 3 sigma) and a bias random walk (bias instability is not
  in the data sheet: our assumption of 0.2 mg per square root of minute, the data sheet's
  offset temperature drift of 0.2 mg/K for one kelvin a minute).
- `VerticalFilter`, a Kalman filter on (height, vertical speed, accelerometer bias): the
  accelerometer drives the prediction, the barometer's altitude corrects it. While the robot
  stands still in the car before the door closes the barometer pins the speed to zero and the
  accelerometer's offset is learnt. `mark` (at the door's close) takes the reference height;
  `displacement` is the height now less that.

Pure: times are passed in, randomness from a passed generator. ``bench/nav.py`` measures the
displacement error over many seeded trips (docs/missions.md, "Altimeter").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "BMI088",
    "BMP390",
    "GRAVITY",
    "Barometer",
    "BarometerSpec",
    "Imu",
    "ImuSpec",
    "Trip",
    "VerticalFilter",
    "pressure_altitude",
    "pressure_at",
    "simulate_ride",
]

FloatArray = NDArray[np.float64]
GRAVITY = 9.80665  # m/s^2
MG = GRAVITY / 1000.0
SEA_LEVEL_PA = 101_325.0
_ISA_K, _ISA_N = 2.25577e-5, 5.25588  # p = p0 (1 - k h)^n, the ISA troposphere


def pressure_at(height_m: float, reference_pa: float = SEA_LEVEL_PA) -> float:
    """Pressure (Pa) at `height_m` above the level where it is `reference_pa` (ISA)."""
    return reference_pa * (1.0 - _ISA_K * height_m) ** _ISA_N


def pressure_altitude(pressure_pa: float, reference_pa: float = SEA_LEVEL_PA) -> float:
    """Height (m) above the level of `reference_pa` where the pressure is `pressure_pa`."""
    return (1.0 - (pressure_pa / reference_pa) ** (1.0 / _ISA_N)) / _ISA_K


def _pa_per_m(reference_pa: float) -> float:
    return reference_pa * _ISA_K * _ISA_N  # |dp/dh| at the reference level


@dataclass(frozen=True)
class BarometerSpec:
    rate_hz: float = 25.0
    noise_m: float = 0.05  # RMS
    offset_sigma_m: float = 0.25 / 3
    drift_m_per_sqrt_s: float = 0.01
    resolution_pa: float = 0.016
    reference_pa: float = SEA_LEVEL_PA


@dataclass(frozen=True)
class ImuSpec:
    rate_hz: float = 100.0
    noise_density: float = 175e-6 * GRAVITY  # m/s^2 per sqrt(Hz)
    offset_sigma: float = 20.0 * MG / 3  # m/s^2
    bias_walk: float = 0.2 * MG / math.sqrt(60.0)  # m/s^2 per sqrt(s)

    @property
    def noise_sigma(self) -> float:
        """White noise of one sample (m/s^2): the density over a bandwidth of ODR / 2."""
        return self.noise_density * math.sqrt(self.rate_hz / 2)


BMP390 = BarometerSpec()
BMI088 = ImuSpec()


class _Sampled:
    """A sensor sampled at its rate: `_due` says whether a sample is due at `t`."""

    def __init__(self, rate_hz: float, start_s: float) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.period_s = 1.0 / rate_hz
        self._next = start_s
        self._last: float | None = None

    def _due(self, t: float) -> float | None:
        """The time since the last sample when one is due at `t`, else None."""
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t}")
        if t + 1e-9 < self._next:
            return None
        elapsed = 0.0 if self._last is None else t - self._last
        self._last = t
        self._next = max(self._next + self.period_s, t + self.period_s / 2)
        return elapsed


class Barometer(_Sampled):
    """Pressure readings (Pa) of the robot's barometer, `rng`-seeded."""

    def __init__(
        self, rng: np.random.Generator, spec: BarometerSpec = BMP390, *, start_s: float = 0.0
    ) -> None:
        super().__init__(spec.rate_hz, start_s)
        self.spec, self.rng = spec, rng
        self.offset_m = float(rng.normal(0.0, spec.offset_sigma_m))

    def poll(self, t: float, height_m: float) -> float | None:
        """The reading at time `t` (s) for the true height `height_m`, if one is due."""
        elapsed = self._due(t)
        if elapsed is None:
            return None
        s = self.spec
        self.offset_m += float(self.rng.normal(0.0, s.drift_m_per_sqrt_s * math.sqrt(elapsed)))
        noise_m = float(self.rng.normal(0.0, s.noise_m))
        pressure = pressure_at(height_m + self.offset_m + noise_m, s.reference_pa)
        return round(pressure / s.resolution_pa) * s.resolution_pa


class Imu(_Sampled):
    """Vertical specific force readings (m/s^2, up; gravity included), `rng`-seeded."""

    def __init__(
        self, rng: np.random.Generator, spec: ImuSpec = BMI088, *, start_s: float = 0.0
    ) -> None:
        super().__init__(spec.rate_hz, start_s)
        self.spec, self.rng = spec, rng
        self.bias = float(rng.normal(0.0, spec.offset_sigma))

    def poll(self, t: float, accel_mps2: float) -> float | None:
        """The reading at time `t` for the true vertical acceleration, if one is due."""
        elapsed = self._due(t)
        if elapsed is None:
            return None
        self.bias += float(self.rng.normal(0.0, self.spec.bias_walk * math.sqrt(elapsed)))
        return accel_mps2 + GRAVITY + self.bias + float(self.rng.normal(0.0, self.spec.noise_sigma))


@dataclass(frozen=True)
class Trip:
    """A car trip of `distance_m` (signed, up positive) from `start_s`: trapezoidal speed,
    `speed_mps` cruise and `accel_mps2` (the site's timing), a triangle when too short."""

    distance_m: float
    start_s: float = 0.0
    speed_mps: float = 1.0
    accel_mps2: float = 0.8

    @property
    def _phases(self) -> tuple[float, float, float]:
        d = abs(self.distance_m)
        peak = min(self.speed_mps, math.sqrt(d * self.accel_mps2))
        ramp = peak / self.accel_mps2
        cruise = (d - peak * ramp) / peak if peak > 0 else 0.0
        return peak, ramp, cruise

    @property
    def duration_s(self) -> float:
        _, ramp, cruise = self._phases
        return 2 * ramp + cruise

    def accel(self, t: float) -> float:
        _, ramp, cruise = self._phases
        tau = t - self.start_s
        sign = math.copysign(1.0, self.distance_m)
        if 0 <= tau < ramp:
            return sign * self.accel_mps2
        if ramp + cruise <= tau < 2 * ramp + cruise:
            return -sign * self.accel_mps2
        return 0.0

    def height(self, t: float) -> float:
        peak, ramp, cruise = self._phases
        a, tau = self.accel_mps2, min(max(t - self.start_s, 0.0), 2 * ramp + cruise)
        if tau < ramp:
            h = a * tau**2 / 2
        elif tau < ramp + cruise:
            h = peak * ramp / 2 + peak * (tau - ramp)
        else:
            left = 2 * ramp + cruise - tau
            h = abs(self.distance_m) - a * left**2 / 2
        return math.copysign(h, self.distance_m) if self.distance_m else 0.0


class VerticalFilter:
    """Kalman filter on ``x = (height m, speed m/s, accelerometer bias m/s^2)``.

    Feed it every IMU reading (`predict`) and every barometer reading (`update`, taken at the
    time of the latest IMU reading); it starts at the first barometer reading.
    """

    def __init__(self, imu: ImuSpec = BMI088, barometer: BarometerSpec = BMP390) -> None:
        self.imu, self.barometer = imu, barometer
        self.x = np.zeros(3)
        self.p = np.diag([1.0, 0.01, (3 * imu.offset_sigma) ** 2])
        self.t: float | None = None
        self.reference_m: float | None = None

    @property
    def started(self) -> bool:
        return self.t is not None

    @property
    def height_m(self) -> float:
        return float(self.x[0])

    @property
    def speed_mps(self) -> float:
        return float(self.x[1])

    def predict(self, t: float, specific_force: float) -> None:
        """Propagate to `t` with the IMU reading (m/s^2, gravity included)."""
        if self.t is None:
            return
        dt = t - self.t
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"IMU reading at {t} s before the filter's time {self.t} s")
        accel = specific_force - GRAVITY
        f = np.array([[1.0, dt, -dt * dt / 2], [0.0, 1.0, -dt], [0.0, 0.0, 1.0]])
        g = np.array([dt * dt / 2, dt, 0.0])
        self.x = f @ self.x + g * accel
        q = np.outer(g, g) * self.imu.noise_sigma**2
        q[0, 0] += self.barometer.drift_m_per_sqrt_s**2 * dt  # the barometer's drift
        q[2, 2] += self.imu.bias_walk**2 * dt
        self.p = f @ self.p @ f.T + q
        self.t = t

    def update(self, t: float, pressure_pa: float) -> None:
        """Correct with a barometer reading (Pa) at `t`."""
        z = pressure_altitude(pressure_pa, self.barometer.reference_pa)
        if self.t is None:
            self.x[0], self.t = z, t
            return
        r = self.barometer.noise_m**2
        h = np.array([1.0, 0.0, 0.0])
        s = float(h @ self.p @ h) + r
        k = self.p @ h / s
        self.x = self.x + k * (z - self.x[0])
        self.p = (np.eye(3) - np.outer(k, h)) @ self.p

    def mark(self) -> None:
        """Take the current height as the reference (the car's door closed)."""
        if self.t is None:
            raise ValueError("the filter has no barometer reading yet")
        self.reference_m = self.height_m

    @property
    def displacement_m(self) -> float:
        """Height now less the height at `mark`."""
        if self.reference_m is None:
            raise ValueError("no reference height: call mark() when the door closes")
        return self.height_m - self.reference_m


@dataclass(frozen=True)
class RideErrors:
    """Displacement errors (m) of one simulated ride: when the door opens at the end, and the
    worst from the door's close on."""

    at_door_open_m: float
    worst_m: float


def simulate_ride(
    rng: np.random.Generator,
    distance_m: float,
    *,
    closed_at_s: float = 5.0,
    floor_elevation_m: float = 0.0,
    step_s: float = 0.01,
) -> RideErrors:
    """A robot standing in the car from t = 0 with both sensors on; the door closes at
    `closed_at_s` (`VerticalFilter.mark`), the car leaves a second later on a `Trip` of
    `distance_m`, the door opens a second after it stops."""
    barometer, imu, vertical = Barometer(rng), Imu(rng), VerticalFilter()
    trip = Trip(distance_m, start_s=closed_at_s + 1.0)
    opens_at = trip.start_s + trip.duration_s + 1.0
    worst = 0.0
    for k in range(round(opens_at / step_s) + 1):
        t = k * step_s
        if (accel := imu.poll(t, trip.accel(t))) is not None:
            vertical.predict(t, accel)
        if (pressure := barometer.poll(t, floor_elevation_m + trip.height(t))) is not None:
            vertical.update(t, pressure)
        if vertical.reference_m is None and t >= closed_at_s:
            vertical.mark()
        if vertical.reference_m is not None:
            worst = max(worst, abs(vertical.displacement_m - trip.height(t)))
    return RideErrors(vertical.displacement_m - distance_m, worst)
