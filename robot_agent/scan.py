"""2D laser scans: the sensor model and the conversion of ranges to points.

A scan is ``ranges`` ``(L,)`` in metres over beams at ``angle_min + i * angle_increment``
(radians, counter-clockwise, in the sensor frame, x forward). A range that is NaN, infinite,
below ``range_min`` or not below ``range_max`` is *no return* and carries no point (the
convention of ROS ``sensor_msgs/LaserScan``). The paper's robot carries a Hokuyo UTM-30LX:
1081 beams over 270 degrees (equation (1): ``T = {d_1 .. d_L}``, ``L = 1081``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robot_agent.errors import ScanError

__all__ = [
    "KNOWN_LASERS",
    "SICK_LMS200",
    "SICK_LMS291",
    "UTM_30LX",
    "LaserSpec",
    "points_in_sensor",
    "validate_ranges",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LaserSpec:
    """The geometry and noise of a planar laser scanner."""

    beams: int
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    # range noise: standard deviation (m) below and above `noise_knee_m`
    sigma_near_m: float = 0.0
    sigma_far_m: float = 0.0
    noise_knee_m: float = 10.0
    dropout_probability: float = 0.0

    @property
    def angles(self) -> FloatArray:
        """Beam angles ``(L,)`` in the sensor frame, radians."""
        return self.angle_min + self.angle_increment * np.arange(self.beams, dtype=np.float64)


# Hokuyo UTM-30LX (paper Section 2.2): 1081 beams over 270 degrees (-135..135), 0.25 degree
# steps, 0.1-30 m. The paper's "precision between 30 and 50 mm" is the datasheet's accuracy,
# +-30 mm up to 10 m and +-50 mm beyond; we read those as two standard deviations (sigma 15 and
# 25 mm; the datasheet's repeatability is sigma < 10 mm and < 30 mm), and drop 1% of returns.
UTM_30LX = LaserSpec(
    beams=1081,
    angle_min=np.deg2rad(-135.0),
    angle_increment=np.deg2rad(0.25),
    range_min=0.1,
    range_max=30.0,
    sigma_near_m=0.015,
    sigma_far_m=0.025,
    noise_knee_m=10.0,
    dropout_probability=0.01,
)

# SICK LMS 200 and LMS 291 (the lasers of most CARMEN/Radish logs): 180 degrees from -90
# (right of the robot), counter-clockwise, at 1 degree (181 beams), 0.5 (361) or 0.25 degrees
# (100 degrees only; not modelled); 80 m range in cm mode, systematic error +-35 mm (we read
# it as two standard deviations), no dropout modelled. The LMS 291 is the outdoor (fog-proof)
# variant with the same geometry. CARMEN logs record 180 or 181 beams at 1 degree, 360 or 361
# at 0.5 (`robot_agent.radish`).
SICK_LMS200 = LaserSpec(
    beams=361,
    angle_min=np.deg2rad(-90.0),
    angle_increment=np.deg2rad(0.5),
    range_min=0.01,
    range_max=80.0,
    sigma_near_m=0.0175,
    sigma_far_m=0.0175,
)
SICK_LMS291 = SICK_LMS200

# every known sensor, by the name a command line or a log parameter may give
KNOWN_LASERS: dict[str, LaserSpec] = {
    "utm-30lx": UTM_30LX,
    "lms200": SICK_LMS200,
    "lms291": SICK_LMS291,
}


def validate_ranges(ranges: object, spec: LaserSpec) -> FloatArray:
    """Check a scan's structure once, at the boundary: ``(L,)`` float64 with ``L = spec.beams``.

    Raises `ScanError` for a wrong shape, a wrong length or non-numeric values. NaN and infinite
    values are allowed: they are no-returns.
    """
    try:
        array = np.asarray(ranges, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ScanError(f"scan ranges are not numbers: {exc}") from exc
    if array.ndim != 1:
        raise ScanError(f"scan ranges must have shape (L,), got {array.shape}")
    if array.shape[0] != spec.beams:
        raise ScanError(f"scan has {array.shape[0]} ranges, the laser has {spec.beams} beams")
    return array


def points_in_sensor(ranges: object, spec: LaserSpec) -> FloatArray:
    """The returns of a scan as points ``(M, 2)`` in the sensor frame, ``M <= L``.

    No-returns (NaN, inf, out of ``[range_min, range_max)``) are dropped; ``M`` may be 0.
    """
    r = validate_ranges(ranges, spec)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(r) & (r >= spec.range_min) & (r < spec.range_max)
    angles = spec.angles[valid]
    return np.column_stack((r[valid] * np.cos(angles), r[valid] * np.sin(angles)))
