"""Real laser data: the Intel Research Lab log (Radish). The reference poses are the log's
SLAM-corrected poses, not survey truth: the bounds are on agreement with that solution."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from robot_agent.errors import LogFormatError, LogWarning
from robot_agent.eval_radish import run_radish_evaluation
from robot_agent.radish import LaserGeometry, read_carmen_log
from robot_agent.scan import points_in_sensor

REPO = Path(__file__).resolve().parents[2]
INTEL_LOG = REPO.parent / "shared" / "data" / "radish" / "intel-corrected.log.gz"
needs_log = pytest.mark.skipif(
    not INTEL_LOG.is_file(), reason=f"the Intel Research Lab log is not at {INTEL_LOG}"
)


@needs_log
def test_reads_the_intel_log() -> None:
    log = read_carmen_log(INTEL_LOG)
    assert len(log) == 910
    assert log.ranges.shape == (910, 180)
    assert log.spec.beams == 180
    assert np.isfinite(log.map_from_laser).all()


@needs_log
def test_localises_real_scans_against_a_map_of_the_corrected_poses() -> None:
    """100 odd scans (not in the map) from guesses 10 cm / 2 deg off, as the robot runs it
    (every check on): the median disagreement with the SLAM pose is under 30 mm and 0.5 deg,
    90 % of the scans are trusted, and the see-through check, on the map's free-space grid,
    refuses at most 2 of them."""
    evaluation = run_radish_evaluation(INTEL_LOG, scans=100, seed=1)
    assert any("see-through: on, free-space grid" in c for c in evaluation.checks)
    assert evaluation.reasons["sees_through_walls"] <= 2
    ok = evaluation.ok
    assert ok.mean() >= 0.9
    assert np.median(evaluation.position_error_m[ok]) < 0.03
    assert np.median(np.rad2deg(evaluation.heading_error_rad[ok])) < 0.5
    assert np.percentile(evaluation.position_error_m[ok], 90) < 0.08


def test_malformed_logs(tmp_path: Path) -> None:
    good = "FLASER 3 1.0 2.0 81.0 0.5 0.5 0.1 0.5 0.5 0.1 12.0 host 12.0\n"
    path = tmp_path / "tiny.log"
    path.write_text("# comment\nODOM 0 0 0 0 0 0 0 host 0\n" + good, encoding="ascii")
    log = read_carmen_log(path)
    assert log.ranges.shape == (1, 3)
    np.testing.assert_allclose(log.map_from_laser, [[0.5, 0.5, 0.1]])
    zipped = tmp_path / "tiny.log.gz"
    with gzip.open(zipped, "wt") as f:
        f.write(good * 2)
    assert len(read_carmen_log(zipped)) == 2
    for text, message in (
        ("ODOM 0 0 0\n", "no FLASER"),
        ("FLASER x 1 2\n", "malformed"),
        ("FLASER 3 1.0 2.0\n", "cut short"),
        ("FLASER 3 1.0 2.0\n" + good, "tiny.log:1: FLASER with 3 ranges is cut short"),
        (
            good + "FLASER 2 1 1 0 0 0 0 0 0 0 h 0\n",
            "tiny.log:2: FLASER with 2 ranges, but the scans from line 1 have 3",
        ),
    ):
        path.write_text(text, encoding="ascii")
        with pytest.raises(LogFormatError, match=message):
            read_carmen_log(path)
    with pytest.raises(LogFormatError, match="cannot read"):
        read_carmen_log(tmp_path / "missing.log")


def _flaser(ranges: np.ndarray, pose: tuple[float, float, float] = (1.0, 2.0, 0.3)) -> str:
    values = " ".join(f"{r:.3f}" for r in ranges)
    x, y, theta = pose
    return f"FLASER {ranges.shape[0]} {values} {x} {y} {theta} {x} {y} {theta} 1.0 host 1.0\n"


@pytest.mark.parametrize(
    ("beams", "first_deg", "step_deg", "last_deg"),
    [
        (180, -90.0, 1.0, 89.0),
        (181, -90.0, 1.0, 90.0),
        (360, -90.0, 0.5, 89.5),
        (361, -90.0, 0.5, 90.0),
        (1081, -135.0, 0.25, 135.0),
    ],
)
def test_beam_geometry_of_each_known_laser(
    tmp_path: Path, beams: int, first_deg: float, step_deg: float, last_deg: float
) -> None:
    """A wall 2 m ahead of the sensor, seen by every beam count: the beams fall where the
    laser puts them (the last at +90 for a 361-beam SICK, not +89.5)."""
    angles = np.deg2rad(first_deg + step_deg * np.arange(beams))
    ranges = np.where(np.abs(np.cos(angles)) > 0.2, 2.0 / np.maximum(np.cos(angles), 1e-9), 81.9)
    ranges = np.where(np.cos(angles) > 0.2, ranges, 81.9)
    path = tmp_path / f"laser{beams}.log"
    path.write_text(_flaser(ranges) * 3, encoding="ascii")
    log = read_carmen_log(path)
    assert log.ranges.shape == (3, beams)
    np.testing.assert_allclose(
        np.rad2deg(log.spec.angles[[0, 1, -1]]),
        [first_deg, first_deg + step_deg, last_deg],
        atol=1e-9,
    )
    points = points_in_sensor(log.ranges[0], log.spec)
    assert points.shape[0] == np.count_nonzero(np.cos(angles) > 0.2)
    np.testing.assert_allclose(points[:, 0], 2.0, atol=2e-3)  # the wall, where it is


def test_a_cut_last_line_is_skipped_with_a_warning(tmp_path: Path) -> None:
    whole = _flaser(np.full(361, 3.0))
    path = tmp_path / "killed.log"
    path.write_text(whole * 4 + whole[: len(whole) // 2], encoding="ascii")
    with pytest.warns(LogWarning, match="killed.log:5: FLASER with 361 ranges is cut short"):
        log = read_carmen_log(path)
    assert log.ranges.shape == (4, 361)
    path.write_text(whole * 4 + whole[: len(whole) // 2] + "\n\n", encoding="ascii")
    with pytest.warns(LogWarning, match="cut short"):
        assert len(read_carmen_log(path)) == 4


def test_params_of_the_log_give_the_geometry(tmp_path: Path) -> None:
    """PARAM lines (field of view, resolution, max range) win over the beam-count default."""
    ranges = np.full(181, 4.0)
    ranges[::10] = 50.0  # the logger's no-return value: the robot's max range
    params = (
        "PARAM laser_front_laser_fov 100 host 0\n"
        "PARAM laser_front_laser_resolution 0.5 host 0\n"
        "PARAM robot_front_laser_max 50.0 host 0\n"
    )
    path = tmp_path / "params.log"
    path.write_text(params + _flaser(ranges) * 2, encoding="ascii")
    log = read_carmen_log(path)
    np.testing.assert_allclose(np.rad2deg(log.spec.angles[[0, -1]]), [-50.0, 40.0])
    assert log.spec.range_max == 50.0
    assert points_in_sensor(log.ranges[0], log.spec).shape[0] == 181 - 19


def test_geometry_from_the_caller_and_an_inferred_no_return_value(tmp_path: Path) -> None:
    ranges = np.full(100, 4.0)
    ranges[::4] = 50.0  # no PARAM: a reading recurring at the log's top is its no-return
    path = tmp_path / "bare.log"
    path.write_text(_flaser(ranges) * 2, encoding="ascii")
    with pytest.warns(LogWarning, match="exactly 50.0 m"):
        log = read_carmen_log(path)
    assert log.spec.range_max == 50.0
    assert points_in_sensor(log.ranges[0], log.spec).shape[0] == 75
    geometry = LaserGeometry(angle_min=-1.0, angle_increment=0.02, no_return_m=60.0)
    log = read_carmen_log(path, geometry=geometry)
    np.testing.assert_allclose(log.spec.angles[[0, -1]], [-1.0, -1.0 + 0.02 * 99])
    assert log.spec.range_max == 60.0
    assert points_in_sensor(log.ranges[0], log.spec).shape[0] == 100
