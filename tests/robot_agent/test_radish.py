"""Real laser data: the Intel Research Lab log (Radish). The reference poses are the log's
SLAM-corrected poses, not survey truth: the bounds are on agreement with that solution."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from robot_agent.errors import LogFormatError
from robot_agent.eval_radish import run_radish_evaluation
from robot_agent.radish import read_carmen_log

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
    """100 odd scans (not in the map) from guesses 10 cm / 2 deg off: the median disagreement
    with the SLAM pose is under 30 mm and 0.5 deg, and 90 % of the scans are trusted."""
    evaluation = run_radish_evaluation(INTEL_LOG, scans=100, seed=1)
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
        (good + "FLASER 2 1 1 0 0 0 0 0 0 0 h 0\n", "cut short"),
    ):
        path.write_text(text, encoding="ascii")
        with pytest.raises(LogFormatError, match=message):
            read_carmen_log(path)
    with pytest.raises(LogFormatError, match="cannot read"):
        read_carmen_log(tmp_path / "missing.log")
