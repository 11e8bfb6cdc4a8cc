"""Real laser data: CARMEN logs as distributed by Radish (the Intel Research Lab log).

``FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta ipc_timestamp hostname logger_ts``:
``n`` ranges (m), one per degree from -90 degrees, counter-clockwise; a range of 81 m or more
is no return. ``x y theta`` is the pose-corrected (SLAM) laser pose: a reference for
consistency, not survey ground truth. Other messages (ODOM, NEFF, PARAM, comments) are skipped.
"""

from __future__ import annotations

import gzip
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from robot_agent.errors import LogFormatError
from robot_agent.scan import LaserSpec

__all__ = ["CarmenLog", "carmen_laser_spec", "read_carmen_log"]

FloatArray = NDArray[np.float64]
NO_RETURN_M = 81.0


def carmen_laser_spec(beams: int = 180) -> LaserSpec:
    """A front laser of the CARMEN logs: `beams` beams of 1 degree from -90 degrees."""
    return LaserSpec(
        beams=beams,
        angle_min=-np.pi / 2,
        angle_increment=np.pi / beams,
        range_min=0.01,
        range_max=NO_RETURN_M,
    )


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


def read_carmen_log(path: str | Path, *, max_scans: int | None = None) -> CarmenLog:
    """Read the FLASER messages of a CARMEN log (plain or ``.gz``)."""
    path = Path(path)
    ranges: list[FloatArray] = []
    poses: list[FloatArray] = []
    beams: int | None = None
    try:
        for number, line in enumerate(_lines(path), start=1):
            if not line.startswith("FLASER "):
                continue
            fields = line.split()
            try:
                n = int(fields[1])
                values = np.array(fields[2 : 2 + n + 3], dtype=np.float64)
            except (IndexError, ValueError) as exc:
                raise LogFormatError(f"{path}:{number}: malformed FLASER message") from exc
            if values.shape[0] != n + 3 or (beams is not None and n != beams):
                raise LogFormatError(f"{path}:{number}: FLASER with {n} ranges is cut short")
            beams = n
            ranges.append(values[:n])
            poses.append(values[n:])
            if max_scans is not None and len(ranges) >= max_scans:
                break
    except (OSError, EOFError) as exc:
        raise LogFormatError(f"{path}: cannot read the log: {exc}") from exc
    if not ranges or beams is None:
        raise LogFormatError(f"{path}: no FLASER message")
    return CarmenLog(np.stack(ranges), np.stack(poses), carmen_laser_spec(beams))
