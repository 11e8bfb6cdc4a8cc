"""Real laser data: CARMEN logs as distributed by Radish (the Intel Research Lab log and others).

``FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta ipc_timestamp hostname logger_ts``:
``n`` ranges (m), counter-clockwise from the first beam; ``x y theta`` is the pose-corrected
(SLAM) laser pose: a reference for consistency, not survey ground truth. ``PARAM name value``
lines may give the laser's geometry; other messages (ODOM, NEFF, comments) are skipped.

The laser's geometry comes, in this order, from the log's PARAM lines (``*front_laser_fov``
and ``*front_laser_resolution`` in degrees, ``robot_front_laser_max`` or
``*front_laser_max_range`` in metres), from the caller (`LaserGeometry`), and from the beam
count of the known lasers (`robot_agent.scan.KNOWN_LASERS`):

======  ==============================================  ========================
beams   geometry                                        laser
======  ==============================================  ========================
180     -90 .. +89 degrees, 1 degree steps              SICK LMS 200/291 (CARMEN)
181     -90 .. +90 degrees, 1 degree steps              SICK LMS 200/291
360     -90 .. +89.5 degrees, 0.5 degree steps          SICK LMS 200/291 (CARMEN)
361     -90 .. +90 degrees, 0.5 degree steps            SICK LMS 200/291
1081    -135 .. +135 degrees, 0.25 degree steps         Hokuyo UTM-30LX
other   180 degrees from -90, odd/even rule below       a CARMEN front laser
======  ==============================================  ========================

A field of view ``F`` over ``n`` beams has steps of ``F / (n - 1)`` for an odd ``n`` (both ends
measured) and ``F / n`` for an even one (CARMEN's 180- and 360-beam scans), from ``-F / 2``.
A range at or beyond the no-return value (CARMEN writes the laser's maximum, 81.0 m or more for
a SICK unless the log says otherwise) is no return. When neither the log nor the caller gives
that value and the log's largest reading recurs exactly in 1 % of the readings or more (of 100
or more), on a tenth of the beams or more, and is over twice their median, that reading is the
logger's no-return value: it is used as such, with a `LogWarning` (a 50 m no-return read as a
range would double a map's box).

A last line cut short (a logger killed mid-write) is skipped with a `LogWarning`; a cut line
elsewhere, or a scan whose beam count differs from the first scan's, is a `LogFormatError`
naming the line.
"""

from __future__ import annotations

import gzip
import math
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from robot_agent.errors import LogFormatError, LogWarning
from robot_agent.scan import SICK_LMS200, UTM_30LX, LaserSpec

__all__ = ["CarmenLog", "LaserGeometry", "carmen_laser_spec", "read_carmen_log"]

FloatArray = NDArray[np.float64]
NO_RETURN_M = 81.0  # CARMEN's SICK no-return: 81.0 m or more
SENTINEL_SHARE = 0.01  # the largest reading recurring this often is the no-return value


@dataclass(frozen=True)
class LaserGeometry:
    """What the caller knows of a log's laser; ``None``: from PARAM lines or the beam count.

    Angles in radians (the first beam's, and the step, counter-clockwise); ranges in metres:
    the laser's maximum range and the value the logger writes for no return.
    """

    angle_min: float | None = None
    angle_increment: float | None = None
    max_range_m: float | None = None
    no_return_m: float | None = None


def carmen_laser_spec(beams: int, geometry: LaserGeometry = LaserGeometry()) -> LaserSpec:
    """The laser of a log with `beams` ranges per scan (table in the module docstring), with
    what `geometry` gives in place of the defaults. Any other beam count is read as a CARMEN
    front laser (``FLASER``) is by default: 180 degrees, with the odd/even rule above."""
    base = UTM_30LX if beams == 1081 else SICK_LMS200
    fov = math.radians(270.0 if beams == 1081 else 180.0)
    increment = geometry.angle_increment
    if increment is None:
        increment = fov / _steps(beams)
    angle_min = geometry.angle_min
    if angle_min is None:
        angle_min = -fov / 2 if geometry.angle_increment is None else -increment * _steps(beams) / 2
    max_range = geometry.max_range_m if geometry.max_range_m is not None else base.range_max
    no_return = geometry.no_return_m
    if no_return is None:
        no_return = NO_RETURN_M if base is SICK_LMS200 else max_range
    return replace(
        base,
        beams=beams,
        angle_min=float(angle_min),
        angle_increment=float(increment),
        range_max=float(min(max_range, no_return)),
    )


def _steps(beams: int) -> int:
    """Steps in the field of view: ``n - 1`` for an odd beam count, ``n`` for an even one."""
    return beams - 1 if beams % 2 else beams


@dataclass(frozen=True)
class CarmenLog:
    """``ranges (P, n)`` and the corrected laser poses ``map_from_laser (P, 3)``."""

    ranges: FloatArray
    map_from_laser: FloatArray
    spec: LaserSpec

    def __len__(self) -> int:
        return int(self.ranges.shape[0])


def _lines(path: Path) -> Iterator[str]:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", encoding="ascii", errors="replace") as f:
        yield from f


def _param(fields: list[str], params: dict[str, float]) -> None:
    """Keep the laser's geometry from a ``PARAM name value ...`` line (degrees, metres)."""
    if len(fields) < 3:
        return
    name = fields[1].lower()
    try:
        value = float(fields[2])
    except ValueError:
        return
    if name.endswith("front_laser_fov"):
        params["fov_deg"] = value
    elif name.endswith("front_laser_resolution"):
        params["resolution_deg"] = value
    elif name == "robot_front_laser_max" or name.endswith(
        ("front_laser_max_range", "front_laser_maxrange")
    ):
        params["max_range_m"] = value


def _geometry(beams: int, params: dict[str, float], given: LaserGeometry) -> LaserGeometry:
    """The log's PARAM values where present, else the caller's."""
    fov = params.get("fov_deg")
    resolution = params.get("resolution_deg")
    increment, angle_min = given.angle_increment, given.angle_min
    if resolution is not None:
        increment = math.radians(resolution)
    elif fov is not None:
        increment = math.radians(fov) / _steps(beams)
    if fov is not None:
        angle_min = -math.radians(fov) / 2
    elif resolution is not None and angle_min is None and increment is not None:
        angle_min = -increment * _steps(beams) / 2
    max_range = params.get("max_range_m", given.max_range_m)
    no_return = params.get("max_range_m", given.no_return_m)
    return LaserGeometry(angle_min, increment, max_range, no_return)


def read_carmen_log(
    path: str | Path,
    *,
    geometry: LaserGeometry = LaserGeometry(),
    max_scans: int | None = None,
) -> CarmenLog:
    """Read the FLASER messages of a CARMEN log (plain or ``.gz``), see the module docstring."""
    path = Path(path)
    ranges: list[FloatArray] = []
    poses: list[FloatArray] = []
    params: dict[str, float] = {}
    beams: int | None = None
    first_line = 0
    cut: str | None = None  # a line cut short: an error unless it is the last one
    try:
        for number, line in enumerate(_lines(path), start=1):
            if cut is not None and line.strip():
                raise LogFormatError(cut)
            if line.startswith("PARAM "):
                _param(line.split(), params)
            if not line.startswith("FLASER "):
                continue
            fields = line.split()
            try:
                n = int(fields[1])
            except (IndexError, ValueError) as exc:
                raise LogFormatError(f"{path}:{number}: malformed FLASER message") from exc
            try:
                values = np.array(fields[2 : 2 + n + 3], dtype=np.float64)
            except ValueError:
                values = np.empty(0)
            if values.shape[0] != n + 3:
                cut = f"{path}:{number}: FLASER with {n} ranges is cut short"
                continue
            if beams is not None and n != beams:
                raise LogFormatError(
                    f"{path}:{number}: FLASER with {n} ranges, but the scans from line "
                    f"{first_line} have {beams}: one log, one laser"
                )
            if beams is None:
                beams, first_line = n, number
            ranges.append(values[:n])
            poses.append(values[n:])
            if max_scans is not None and len(ranges) >= max_scans:
                break
    except (OSError, EOFError) as exc:
        raise LogFormatError(f"{path}: cannot read the log: {exc}") from exc
    if cut is not None and ranges:
        warnings.warn(f"{cut}: skipped (the last line)", LogWarning, stacklevel=2)
    if not ranges or beams is None:
        raise LogFormatError(cut if cut is not None else f"{path}: no FLASER message")
    stacked = np.stack(ranges)
    laser = _geometry(beams, params, geometry)
    spec = carmen_laser_spec(beams, laser)
    if laser.no_return_m is None:
        spec = _sentinel(path, stacked, spec)
    return CarmenLog(stacked, np.stack(poses), spec)


def _sentinel(path: Path, ranges: FloatArray, spec: LaserSpec) -> LaserSpec:
    """`spec` with the log's own no-return value when its largest valid reading recurs in
    `SENTINEL_SHARE` of the readings or more (see the module docstring)."""
    valid = ranges[np.isfinite(ranges) & (ranges < spec.range_max)]
    if valid.size == 0:
        return spec
    top = float(valid.max())
    at_top = ranges == top  # (P, n)
    share = float(np.count_nonzero(at_top)) / ranges.size
    beams = float(np.count_nonzero(at_top.any(axis=0))) / ranges.shape[1]
    if ranges.size < 100 or share < SENTINEL_SHARE or beams < 0.1:
        return spec
    if top < 2 * float(np.median(valid)):
        return spec
    warnings.warn(
        f"{path}: {100 * share:.1f} % of the readings are exactly {top} m, the largest: read "
        "as the logger's no-return value (give LaserGeometry(no_return_m=...) to override)",
        LogWarning,
        stacklevel=3,
    )
    return replace(spec, range_max=top)
