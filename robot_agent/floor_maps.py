"""The maps of every floor of a site, built once per process and shared by its robots.

A floor's map is the simulated survey of its geometry file (`robot_agent.survey.
build_survey_map`, doors open, a fixed seed) and its localiser search structure
(`robot_agent.nearest.build_nearest_grid`). Floors that name the same geometry file share
both (floors -1 and 0 of the example site share one, 1-3 another): the survey is the same
because, with every door open, the world the laser sees is the geometry's walls alone.

Built lazily (the first floor a robot asks for) or all at once with `prepare`, and kept in
memory; with a `cache_dir`, the point-cloud map is also kept on disk (`robot_agent.pointmap.
save_map`), named by the SHA-256 of the geometry file's bytes and the survey's settings, so a
later process loads it instead of surveying again (the search grid is always rebuilt: about
2 s a floor). A cached file that does not load is rebuilt and overwritten. Thread-safe: robots
on threads may share one `FloorMaps`.
"""

from __future__ import annotations

import hashlib
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from robot_agent.errors import MapFormatError, SensesError
from robot_agent.nearest import NearestPointGrid, build_nearest_grid
from robot_agent.pointmap import PointMap, load_map, save_map
from robot_agent.survey import FloorScene, build_survey_map, floor_scene
from site_model import Site

__all__ = ["FloorMap", "FloorMaps", "MapBuild"]


@dataclass(frozen=True)
class MapBuild:
    """How one geometry file's map was made: the floors sharing it, its points, where it came
    from (``surveyed`` or ``cache``), and the seconds spent on the map and on its grid."""

    geometry: Path
    floors: tuple[str, ...]
    points: int
    origin: str
    map_s: float
    grid_s: float


@dataclass(frozen=True)
class FloorMap:
    """One floor ready to localise on: its scene (geometry, elevators, world), map and grid."""

    scene: FloorScene
    point_map: PointMap
    grid: NearestPointGrid


class FloorMaps:
    """The floor maps of `site` (module docstring). Unknown floors raise `SensesError`."""

    def __init__(
        self,
        site: Site,
        *,
        seed: int = 0,
        resolution_m: float = 0.02,
        cache_dir: str | Path | None = None,
    ) -> None:
        if not resolution_m > 0:
            raise SensesError(f"map resolution must be positive, got {resolution_m}")
        self.site = site
        self.seed = seed
        self.resolution_m = resolution_m
        self.cache_dir = None if cache_dir is None else Path(cache_dir)
        self._scenes: dict[str, FloorScene] = {}
        self._maps: dict[Path, tuple[PointMap, NearestPointGrid]] = {}
        self._builds: dict[Path, MapBuild] = {}
        self._lock = threading.Lock()

    @property
    def floors(self) -> tuple[str, ...]:
        """The site's floors that have a geometry file (those a robot can localise on)."""
        return tuple(f.name for f in self.site.floors if f.geometry is not None)

    @property
    def builds(self) -> tuple[MapBuild, ...]:
        """The maps made so far, one per geometry file, in the order they were made."""
        return tuple(self._builds.values())

    def prepare(self) -> tuple[MapBuild, ...]:
        """Make every floor's map now (rather than at a robot's first scan there)."""
        for name in self.floors:
            self.floor(name)
        return self.builds

    def scene(self, floor: str) -> FloorScene:
        """The floor's scene (no map is built). Raises `SensesError` for an unknown floor."""
        with self._lock:
            return self._scene(floor)

    def floor(self, floor: str) -> FloorMap:
        """The floor's scene, map and grid, made on first use."""
        with self._lock:
            scene = self._scene(floor)
            geometry = self._geometry_path(floor)
            if geometry not in self._maps:
                self._maps[geometry] = self._make(geometry)
            point_map, grid = self._maps[geometry]
            return FloorMap(scene, point_map, grid)

    def _scene(self, floor: str) -> FloorScene:
        if floor not in self._scenes:
            self._geometry_path(floor)  # the checks, with their messages
            self._scenes[floor] = floor_scene(self.site, floor)
        return self._scenes[floor]

    def _geometry_path(self, floor: str) -> Path:
        try:
            spec = self.site.floor(floor)
        except KeyError:
            known = ", ".join(f.name for f in self.site.floors)
            raise SensesError(
                f"site {self.site.name!r} has no floor {floor!r} (floors: {known})"
            ) from None
        if spec.geometry is None:
            raise SensesError(f"floor {floor!r} has no geometry file in the site file")
        return self.site.resolve(spec.geometry)

    def _make(self, geometry: Path) -> tuple[PointMap, NearestPointGrid]:
        floors = tuple(
            f.name
            for f in self.site.floors
            if f.geometry is not None and self.site.resolve(f.geometry) == geometry
        )
        start = time.perf_counter()
        cached = self._cache_path(geometry)
        point_map, origin = None, "surveyed"
        if cached is not None and cached.is_file():
            try:
                point_map, origin = load_map(cached), "cache"
            except MapFormatError:
                point_map = None  # rebuilt and overwritten below
        if point_map is None:
            point_map = build_survey_map(
                self._scene(floors[0]), resolution_m=self.resolution_m, seed=self.seed
            )
            if cached is not None:
                save_map(cached, point_map)
        map_s = time.perf_counter() - start
        grid = build_nearest_grid(point_map)
        grid_s = time.perf_counter() - start - map_s
        self._builds[geometry] = MapBuild(geometry, floors, len(point_map), origin, map_s, grid_s)
        return point_map, grid

    def _cache_path(self, geometry: Path) -> Path | None:
        if self.cache_dir is None:
            return None
        digest = hashlib.sha256(geometry.read_bytes()).hexdigest()[:16]
        name = f"{geometry.stem}-{digest}-r{self.resolution_m:g}-s{self.seed}.npz"
        return self.cache_dir / name
