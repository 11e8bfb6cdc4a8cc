"""The perception sub-commands of `elevator-broker`, on a copy of the example site."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from broker.cli import main
from robot_agent.pointmap import load_map
from tests.robot_agent.conftest import REPO, SITE_FILE


@pytest.fixture
def site_copy(tmp_path: Path) -> Path:
    shutil.copy(SITE_FILE, tmp_path / "site.yaml")
    shutil.copytree(SITE_FILE.parent / "geometry", tmp_path / "geometry")
    return tmp_path / "site.yaml"


def test_maps_build_writes_every_floor_map(site_copy: Path, capsys) -> None:
    assert main(["maps", "build", "--site", str(site_copy), "--resolution", "0.05"]) == 0
    typical = load_map(site_copy.parent / "maps" / "typical.npz")
    ground = load_map(site_copy.parent / "maps" / "ground.npz")
    assert typical.resolution_m == 0.05 and typical.frame == "map"
    assert "survey" in typical.source
    assert len(typical) > 1000 and len(ground) > 1000
    assert not np.array_equal(typical.points_in_map[:100], ground.points_in_map[:100])
    assert "same map as floor 1" in capsys.readouterr().out


def test_maps_build_user_errors(site_copy: Path, tmp_path: Path, capsys) -> None:
    assert main(["maps", "build", "--site", str(tmp_path / "nope.yaml")]) == 2
    assert "cannot read the site file" in capsys.readouterr().err
    assert main(["maps", "build", "--site", str(site_copy), "--resolution", "0"]) == 2
    (site_copy.parent / "geometry" / "typical.yaml").write_text("format: x\n", encoding="utf-8")
    assert main(["maps", "build", "--site", str(site_copy)]) == 2
    assert "floor 1" in capsys.readouterr().err


def test_evaluate_door_writes_plots_and_a_table(site_copy: Path, tmp_path: Path) -> None:
    out = tmp_path / "door"
    assert (
        main(["evaluate", "door", "--site", str(site_copy), "--out", str(out), "--rate", "4"]) == 0
    )
    for name in (
        "fig09-active-points",
        "fig10-inlier-distance",
        "fig11-pose-variation",
        "fig12-door-states",
        "door-state-timeline",
    ):
        assert (out / f"{name}.png").stat().st_size > 10_000
    table = (out / "door-evaluation.md").read_text(encoding="utf-8")
    assert "~760 of 1081" in table and "| ours |" in table
    assert (
        main(["evaluate", "door", "--site", str(site_copy), "--out", str(out), "--elevator", "E9"])
        == 2
    )


def test_evaluate_radish_user_errors(tmp_path: Path, capsys) -> None:
    assert (
        main(["evaluate", "radish", "--log", str(tmp_path / "x.log"), "--out", str(tmp_path)]) == 2
    )
    assert "no such log file" in capsys.readouterr().err
    (tmp_path / "x.log").write_text("nothing here\n", encoding="ascii")
    assert (
        main(["evaluate", "radish", "--log", str(tmp_path / "x.log"), "--out", str(tmp_path)]) == 2
    )
    assert "no FLASER" in capsys.readouterr().err


def test_repository_does_not_commit_generated_maps() -> None:
    ignored = (REPO / ".gitignore").read_text(encoding="utf-8")
    assert "examples/*/maps/" in ignored
