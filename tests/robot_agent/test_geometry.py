"""The example site's floor geometry: valid files, waypoints in free space and reachable, the
elevator hall identical on every floor, and clear errors for malformed files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from robot_agent.errors import GeometryError
from robot_agent.geometry import FloorGeometry, load_geometry, parse_geometry
from robot_agent.survey import floor_scene
from site_model import Site

ROBOT_RADIUS_M = 0.25
CELL_M = 0.05


def _segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance ``(N,)`` from points ``(N, 2)`` to the nearest segment ``(S, 2, 2)``."""
    a, b = segments[None, :, 0], segments[None, :, 1]
    ab = b - a
    t = np.clip(((points[:, None] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    closest = a + t[..., None] * ab
    return np.linalg.norm(points[:, None] - closest, axis=-1).min(axis=1)


def _free_space(geometry: FloorGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cells where a robot of ROBOT_RADIUS_M fits (glass is a wall for it), labelled."""
    walls = np.concatenate((geometry.walls, geometry.glass))
    lo, hi = walls.reshape(-1, 2).min(0) - 1, walls.reshape(-1, 2).max(0) + 1
    shape = tuple(np.ceil((hi - lo) / CELL_M).astype(int))
    t = np.linspace(0.0, 1.0, 400)[None, :, None]  # 400 samples per segment (<= 3 cm apart)
    samples = (walls[:, None, 0] + t * (walls[:, None, 1] - walls[:, None, 0])).reshape(-1, 2)
    occupied = np.zeros(shape, dtype=bool)
    occupied[tuple(((samples - lo) / CELL_M).astype(int).T)] = True
    clearance = ndimage.distance_transform_edt(~occupied) * CELL_M
    labels, _ = ndimage.label(clearance > ROBOT_RADIUS_M + CELL_M)
    return labels, lo, np.empty(0)


def test_waypoints_are_free_and_reachable(site: Site) -> None:
    free_space = {}
    for floor in site.floors:
        scene = floor_scene(site, floor.name)  # elevator doors open: not walls
        walls = np.concatenate((scene.geometry.walls, scene.geometry.glass))
        if floor.geometry not in free_space:  # floors sharing a geometry file share the grid
            free_space[floor.geometry] = _free_space(scene.geometry)
        labels, lo, _ = free_space[floor.geometry]
        corridor = labels[tuple(((np.array([1.5, 1.5]) - lo) / CELL_M).astype(int))]
        assert corridor > 0
        behind_the_north_wall = tuple(((np.array([5.0, 5.0]) - lo) / CELL_M).astype(int))
        assert labels[behind_the_north_wall] != corridor  # the check can fail
        for name, wp in floor.waypoints.items():
            xy = np.array([wp.x, wp.y])
            assert _segment_distance(xy[None], walls)[0] > ROBOT_RADIUS_M, (floor.name, name)
            cell = tuple(((xy - lo) / CELL_M).astype(int))
            assert labels[cell] == corridor, f"{name} on floor {floor.name} is not reachable"


def test_elevator_hall_is_identical_on_every_floor(site: Site) -> None:
    """Paper Section 2.3: the area of the elevators is the same on all floors."""

    def hall(geometry: FloorGeometry) -> set[tuple[float, ...]]:
        inside = np.all(
            (geometry.walls >= [10.5, -0.5]) & (geometry.walls <= [19.0, 5.0]), axis=(1, 2)
        )
        return {tuple(np.round(s.reshape(-1), 3)) for s in geometry.walls[inside]}

    typical = load_geometry(site.resolve("geometry/typical.yaml"))
    ground = load_geometry(site.resolve("geometry/ground.yaml"))
    assert hall(typical) == hall(ground)
    assert len(hall(typical)) > 10
    assert not np.array_equal(typical.walls, ground.walls)  # the floors differ elsewhere


def test_glass_is_kept_apart(site: Site) -> None:
    typical = load_geometry(site.resolve("geometry/typical.yaml"))
    assert typical.glass.shape[0] >= 2
    assert typical.survey_path.shape[1] == 2


@pytest.mark.parametrize(
    ("document", "message"),
    [
        ({"format": "x", "version": 1, "walls": [{"points": [[0, 0], [1, 0]]}]}, "format"),
        (
            {
                "format": "fleet-elevator-broker/geometry",
                "version": 2,
                "walls": [{"points": [[0, 0], [1, 0]]}],
            },
            "version",
        ),
        ({"format": "fleet-elevator-broker/geometry", "version": 1, "walls": []}, "walls"),
        (
            {
                "format": "fleet-elevator-broker/geometry",
                "version": 1,
                "walls": [{"points": [[0, 0]]}],
            },
            "walls.0.points",
        ),
        (
            {
                "format": "fleet-elevator-broker/geometry",
                "version": 1,
                "walls": [{"points": [[0, 0], [1, "a"]]}],
            },
            "walls.0.points",
        ),
        (
            {
                "format": "fleet-elevator-broker/geometry",
                "version": 1,
                "walls": [{"points": [[0, 0], [1, 0]], "kind": "mirror"}],
            },
            "kind",
        ),
        (
            {
                "format": "fleet-elevator-broker/geometry",
                "version": 1,
                "walls": [{"points": [[0, 0], [1, 0]]}],
                "doors": [],
            },
            "doors",
        ),
        ([1, 2, 3], "top level"),
    ],
)
def test_malformed_geometry_raises_geometry_error(document: object, message: str) -> None:
    with pytest.raises(GeometryError, match=message):
        parse_geometry(document, where="test.yaml")


def test_unreadable_geometry_files(tmp_path: Path) -> None:
    with pytest.raises(GeometryError, match="cannot read"):
        load_geometry(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("walls: [unclosed", encoding="utf-8")
    with pytest.raises(GeometryError, match="not valid YAML"):
        load_geometry(tmp_path / "bad.yaml")
