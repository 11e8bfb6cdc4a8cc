"""The point-cloud map format: round trip, voxel filter, maps from registered scans, and clear
errors for malformed files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from robot_agent.errors import MapFormatError, RobotAgentError
from robot_agent.nearest import build_nearest_grid
from robot_agent.pointmap import PointMap, build_map, load_map, save_map, voxel_filter
from robot_agent.se2 import invert, transform_points


def test_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    original = PointMap(rng.uniform(-10, 10, (500, 2)), "map", 0.02, "test: random points")
    save_map(tmp_path / "deep" / "floor.npz", original)
    loaded = load_map(tmp_path / "deep" / "floor.npz")
    np.testing.assert_array_equal(loaded.points_in_map, original.points_in_map)
    assert (loaded.frame, loaded.resolution_m, loaded.source) == (
        "map",
        0.02,
        "test: random points",
    )


def test_voxel_filter_keeps_one_centroid_per_voxel() -> None:
    points = np.array([[0.01, 0.01], [0.03, 0.03], [0.51, 0.0], [1.2, 1.2]])
    filtered = voxel_filter(points, 0.5)
    np.testing.assert_allclose(filtered, [[0.02, 0.02], [0.51, 0.0], [1.2, 1.2]])
    np.testing.assert_array_equal(voxel_filter(points, 0.0), points)


def test_build_map_from_registered_scans() -> None:
    wall = np.column_stack((np.linspace(0.01, 4.99, 200), np.full(200, 2.01)))  # map frame
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.3], [2.0, -0.5, -0.4]])
    scans = [transform_points(invert(p), wall) for p in poses]  # each in its sensor frame
    built = build_map(scans, poses, resolution_m=0.05, source="three scans")
    np.testing.assert_allclose(built.points_in_map[:, 1], 2.01, atol=1e-9)
    assert len(built) == 100  # one point per 5 cm voxel along the wall
    with pytest.raises(ValueError, match="3 scans but 2 poses"):
        build_map(scans, poses[:2], resolution_m=0.05)


def _write(path: Path, **members: np.ndarray) -> Path:
    with path.open("wb") as f:
        np.savez(f, **members)
    return path


META = {
    "format": "fleet-elevator-broker/pointmap",
    "version": 1,
    "frame": "map",
    "resolution_m": 0.02,
    "source": "x",
}


@pytest.mark.parametrize(
    ("members", "message"),
    [
        ({"points": np.zeros((3, 2))}, "needs members"),
        ({"points": np.zeros((3, 2)), "meta": np.array("not json")}, "not JSON"),
        (
            {"points": np.zeros((3, 2)), "meta": np.array(json.dumps({**META, "format": "x"}))},
            "meta.format",
        ),
        (
            {"points": np.zeros((3, 2)), "meta": np.array(json.dumps({**META, "version": 9}))},
            "version",
        ),
        ({"points": np.zeros((3, 3)), "meta": np.array(json.dumps(META))}, "shape"),
        ({"points": np.zeros((0, 2)), "meta": np.array(json.dumps(META))}, "shape"),
        ({"points": np.full((3, 2), np.nan), "meta": np.array(json.dumps(META))}, "finite"),
        ({"points": np.zeros((3, 2), np.float32), "meta": np.array(json.dumps(META))}, "float64"),
        (
            {"points": np.zeros((3, 2)), "meta": np.array(json.dumps({**META, "frame": ""}))},
            "meta.frame",
        ),
        (
            {
                "points": np.zeros((3, 2)),
                "meta": np.array(json.dumps({**META, "resolution_m": "a"})),
            },
            "resolution_m",
        ),
        ({"points": np.zeros((3, 2)), "meta": np.array([1, 2])}, "0-d string"),
    ],
)
def test_malformed_map_files_raise_map_format_error(
    tmp_path: Path, members: dict, message: str
) -> None:
    path = _write(tmp_path / "bad.npz", **members)
    with pytest.raises(MapFormatError, match=message) as caught:
        load_map(path)
    assert str(path) in str(caught.value)


def test_not_a_map_file(tmp_path: Path) -> None:
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(MapFormatError, match="not a map file"):
        load_map(tmp_path / "text.npz")
    with pytest.raises(MapFormatError, match="cannot read"):
        load_map(tmp_path / "missing.npz")
    pickled = tmp_path / "pickled.npz"
    with pickled.open("wb") as f:
        np.savez(f, points=np.array([object()], dtype=object), meta=np.array(json.dumps(META)))
    with pytest.raises(RobotAgentError):
        load_map(pickled)


def test_grid_agrees_with_an_exact_search() -> None:
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(1)
    points = rng.uniform(0, 10, (3000, 2))
    grid = build_nearest_grid(PointMap(points), cell_m=0.02, margin_m=0.5)
    queries = rng.uniform(-0.2, 10.2, (5000, 2))
    index, distance = grid.query(queries)
    exact_distance, exact_index = cKDTree(points).query(queries)
    assert (index == exact_index).mean() > 0.99
    assert np.all(distance <= exact_distance + 0.03)
    _, far = grid.query(np.array([[500.0, 500.0], [-3.0, 5.0]]))
    assert np.all(far > 0.5)  # off the grid or beyond the margin: never a match


def _scanned_map() -> PointMap:
    wall = np.column_stack((np.linspace(0.01, 4.99, 200), np.full(200, 2.01)))
    poses = np.array([[0.0, 0.0, 0.3], [1.0, 0.5, 0.3], [2.0, -0.5, -0.4]])
    scans = [transform_points(invert(p), wall) for p in poses]
    return build_map(scans, poses, resolution_m=0.05, source="three scans")


def test_version_2_round_trip_keeps_the_free_space(tmp_path: Path) -> None:
    built = _scanned_map()
    assert built.free_space is not None and built.free_space.occupied.any()
    save_map(tmp_path / "floor.npz", built)
    with np.load(tmp_path / "floor.npz") as archive:
        meta = json.loads(str(archive["meta"]))
        assert set(archive.files) == {"points", "meta", "hits", "misses"}
    assert meta["version"] == 2
    loaded = load_map(tmp_path / "floor.npz")
    assert loaded.free_space is not None
    np.testing.assert_array_equal(loaded.free_space.hits, built.free_space.hits)
    np.testing.assert_array_equal(loaded.free_space.misses, built.free_space.misses)
    np.testing.assert_array_equal(loaded.free_space.occupied, built.free_space.occupied)
    np.testing.assert_allclose(loaded.free_space.origin, built.free_space.origin)
    assert build_nearest_grid(loaded).free_space is loaded.free_space
    points_only = PointMap(built.points_in_map)
    save_map(tmp_path / "points.npz", points_only)
    assert load_map(tmp_path / "points.npz").free_space is None


def test_version_1_files_still_load(tmp_path: Path) -> None:
    path = _write(tmp_path / "old.npz", points=np.ones((3, 2)), meta=np.array(json.dumps(META)))
    loaded = load_map(path)
    assert loaded.free_space is None and len(loaded) == 3


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"free_space": {"origin": [0, 0]}}, "'origin', 'cell_m'"),
        ({"free_space": {"origin": [0, "a"], "cell_m": 0.05}}, "origin"),
        ({"free_space": {"origin": [0, 0], "cell_m": -1}}, "cell_m"),
        ({"free_space": None}, "without 'meta.free_space'"),
    ],
)
def test_malformed_free_space(tmp_path: Path, change: dict, message: str) -> None:
    counts = np.zeros((4, 5), dtype=np.uint16)
    meta = {**META, "version": 2, **change}
    path = _write(
        tmp_path / "bad.npz",
        points=np.ones((3, 2)),
        meta=np.array(json.dumps(meta)),
        hits=counts,
        misses=counts,
    )
    with pytest.raises(MapFormatError, match=message):
        load_map(path)
    meta = {**META, "version": 2, "free_space": {"origin": [0, 0], "cell_m": 0.05}}
    bad_counts = _write(
        tmp_path / "counts.npz",
        points=np.ones((3, 2)),
        meta=np.array(json.dumps(meta)),
        hits=counts,
        misses=counts.astype(np.int32),
    )
    with pytest.raises(MapFormatError, match="uint16"):
        load_map(bad_counts)
