"""Point-cloud floor maps: the reference cloud ``M = {r_1 .. r_K}`` of equation (2).

A map is a set of 2D points in a named frame (``map``: metres, x/y of the floor plan) with the
voxel size it was filtered to, a free-text source and, for a map built from scans, the free
space those scans saw (`robot_agent.freespace`). On disk it is a NumPy ``.npz`` archive (no
pickles), specified in ``docs/maps.md``:

- ``points``: float64 ``(K, 2)``, finite, ``K >= 1``;
- ``meta``: a 0-d unicode array holding a JSON object
  ``{"format": "fleet-elevator-broker/pointmap", "version": 2, "frame": str,
  "resolution_m": float, "source": str, "free_space": null | {"origin": [x, y],
  "cell_m": float}}``;
- ``hits``, ``misses``: uint16 ``(nx, ny)``, the free-space counts, when ``free_space`` is set.

Version 1 files (no ``free_space``, no counts) still load, as maps without free space.

`build_map` makes a map as the paper did (Section 2.3): scans registered in the map frame,
merged and voxel-filtered; their rays give the free-space grid.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from robot_agent.errors import MapFormatError
from robot_agent.freespace import FreeSpaceGrid, free_space_grid
from robot_agent.se2 import transform_points

__all__ = [
    "MAP_FORMAT",
    "MAP_VERSION",
    "PointMap",
    "build_map",
    "load_map",
    "save_map",
    "voxel_filter",
]

FloatArray = NDArray[np.float64]
MAP_FORMAT = "fleet-elevator-broker/pointmap"
MAP_VERSION = 2
READABLE_VERSIONS = (1, 2)


@dataclass(frozen=True)
class PointMap:
    """Map points ``(K, 2)`` in `frame`, voxel-filtered at `resolution_m` (0: unfiltered), and
    the free space the mapping scans saw (None: not known, as for a map of points only)."""

    points_in_map: FloatArray
    frame: str = "map"
    resolution_m: float = 0.0
    source: str = ""
    free_space: FreeSpaceGrid | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        points = np.asarray(self.points_in_map, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] == 0:
            raise MapFormatError(f"map points must have shape (K>=1, 2), got {points.shape}")
        if not np.isfinite(points).all():
            raise MapFormatError("map points must be finite")
        if not (np.isfinite(self.resolution_m) and self.resolution_m >= 0):
            raise MapFormatError(f"map resolution must be >= 0, got {self.resolution_m}")
        points.setflags(write=False)
        object.__setattr__(self, "points_in_map", points)

    def __len__(self) -> int:
        return int(self.points_in_map.shape[0])


def voxel_filter(points: FloatArray, resolution_m: float) -> FloatArray:
    """One point per occupied square voxel of side `resolution_m`: the centroid of its points.

    ``(N, 2) -> (K, 2)``, ``K <= N``, in the order of the voxels' first points.
    """
    if resolution_m <= 0 or points.shape[0] == 0:
        return points.copy()
    cells = np.floor(points / resolution_m).astype(np.int64)
    _, first, inverse, counts = np.unique(
        cells, axis=0, return_index=True, return_inverse=True, return_counts=True
    )
    inverse = inverse.reshape(-1)
    sums = np.zeros((counts.shape[0], 2))
    np.add.at(sums, inverse, points)
    centroids = sums / counts[:, None]
    return centroids[np.argsort(first, kind="stable")]


def build_map(
    scans_in_sensor: Sequence[FloatArray],
    map_from_sensor: FloatArray,
    *,
    resolution_m: float,
    frame: str = "map",
    source: str = "",
    free_space_cell_m: float | None = 0.05,
) -> PointMap:
    """A map from scans registered in the map frame (paper Section 2.3).

    ``scans_in_sensor``: P arrays ``(M_p, 2)``; ``map_from_sensor``: their poses ``(P, 3)``.
    The merged cloud is voxel-filtered at `resolution_m`; the scans' rays are counted on a
    free-space grid of `free_space_cell_m` cells (None: none).
    """
    poses = np.asarray(map_from_sensor, dtype=np.float64).reshape(-1, 3)
    if poses.shape[0] != len(scans_in_sensor):
        raise ValueError(f"{len(scans_in_sensor)} scans but {poses.shape[0]} poses")
    merged = [transform_points(p, s) for p, s in zip(poses, scans_in_sensor, strict=True)]
    points = np.concatenate(merged) if merged else np.empty((0, 2))
    free_space = None
    if free_space_cell_m is not None and points.shape[0]:
        free_space = free_space_grid(scans_in_sensor, poses, cell_m=free_space_cell_m)
    return PointMap(voxel_filter(points, resolution_m), frame, resolution_m, source, free_space)


def save_map(path: str | Path, point_map: PointMap) -> None:
    """Write a map file (``.npz``, see module docstring); parent folders are created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "format": MAP_FORMAT,
        "version": MAP_VERSION,
        "frame": point_map.frame,
        "resolution_m": point_map.resolution_m,
        "source": point_map.source,
        "free_space": None,
    }
    members: dict[str, NDArray[np.generic]] = {"points": point_map.points_in_map}
    if (fs := point_map.free_space) is not None:
        meta["free_space"] = {"origin": fs.origin.tolist(), "cell_m": fs.cell_m}
        members |= {"hits": fs.hits, "misses": fs.misses}
    with path.open("wb") as f:
        # (numpy's stub types **kwargs as allow_pickle)
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), **members)  # type: ignore[arg-type]


def load_map(path: str | Path) -> PointMap:
    """Read and validate a map file. Raises `MapFormatError` naming the file and the problem."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            members = set(archive.files)
            if not {"points", "meta"} <= members:
                raise MapFormatError(f"{path}: needs members 'points' and 'meta', has {members}")
            points = archive["points"]
            meta_raw = archive["meta"]
            counts = {k: archive[k] for k in ("hits", "misses") if k in members}
    except OSError as exc:
        raise MapFormatError(f"{path}: cannot read the map file: {exc}") from exc
    except (ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise MapFormatError(f"{path}: not a map file (.npz without pickles): {exc}") from exc
    if meta_raw.ndim != 0 or meta_raw.dtype.kind != "U":
        raise MapFormatError(f"{path}: 'meta' must be a 0-d string holding JSON")
    try:
        meta = json.loads(str(meta_raw))
    except json.JSONDecodeError as exc:
        raise MapFormatError(f"{path}: 'meta' is not JSON: {exc}") from exc
    if not isinstance(meta, dict) or meta.get("format") != MAP_FORMAT:
        raise MapFormatError(f"{path}: 'meta.format' must be {MAP_FORMAT!r}")
    if meta.get("version") not in READABLE_VERSIONS:
        raise MapFormatError(f"{path}: unsupported map version {meta.get('version')!r}")
    if points.dtype != np.float64:
        raise MapFormatError(f"{path}: 'points' must be float64, got {points.dtype}")
    frame, resolution, source = meta.get("frame"), meta.get("resolution_m"), meta.get("source")
    if not isinstance(frame, str) or not frame:
        raise MapFormatError(f"{path}: 'meta.frame' must be a non-empty string")
    if not isinstance(resolution, int | float) or isinstance(resolution, bool):
        raise MapFormatError(f"{path}: 'meta.resolution_m' must be a number")
    if not isinstance(source, str):
        raise MapFormatError(f"{path}: 'meta.source' must be a string")
    free_space = _free_space(path, meta.get("free_space"), counts)
    try:
        return PointMap(points, frame, float(resolution), source, free_space)
    except MapFormatError as exc:
        raise MapFormatError(f"{path}: {exc}") from exc


def _free_space(
    path: Path, spec: object, counts: dict[str, NDArray[np.generic]]
) -> FreeSpaceGrid | None:
    """The free-space grid of a map file's ``meta.free_space`` and ``hits``/``misses``."""
    if spec is None:
        if counts:
            raise MapFormatError(f"{path}: 'hits'/'misses' without 'meta.free_space'")
        return None
    if not isinstance(spec, dict) or set(spec) != {"origin", "cell_m"}:
        raise MapFormatError(f"{path}: 'meta.free_space' must be {{'origin', 'cell_m'}} or null")
    origin, cell = spec["origin"], spec["cell_m"]
    if not (
        isinstance(origin, list)
        and len(origin) == 2
        and all(isinstance(v, int | float) and np.isfinite(v) for v in origin)
    ):
        raise MapFormatError(f"{path}: 'meta.free_space.origin' must be two finite numbers")
    if not isinstance(cell, int | float) or isinstance(cell, bool) or not cell > 0:
        raise MapFormatError(f"{path}: 'meta.free_space.cell_m' must be a positive number")
    hits, misses = counts.get("hits"), counts.get("misses")
    if hits is None or misses is None:
        raise MapFormatError(f"{path}: 'meta.free_space' needs members 'hits' and 'misses'")
    for name, a in (("hits", hits), ("misses", misses)):
        if a.dtype != np.uint16 or a.ndim != 2 or a.shape != hits.shape or 0 in a.shape:
            raise MapFormatError(f"{path}: {name!r} must be uint16 (nx, ny), as 'hits'")
    return FreeSpaceGrid(
        np.asarray(hits, dtype=np.uint16),
        np.asarray(misses, dtype=np.uint16),
        np.array(origin, dtype=np.float64),
        float(cell),
    )
