"""The compiled kernels cache in the user's cache folder (or NUMBA_CACHE_DIR), never in the
checkout."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import robot_agent

PACKAGE = Path(robot_agent.__file__).resolve().parent
COMPILE = (
    "import numpy as np\n"
    "from robot_agent.icp_stats import _pair_statistics\n"
    "_pair_statistics(np.zeros(2, complex), 1j, np.zeros((2, 2)), np.array([0, -1]),"
    " np.zeros(2), np.zeros((3, 3)))\n"
)


def _compile_with(env: dict[str, str]) -> None:
    base = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    subprocess.run([sys.executable, "-c", COMPILE], env=base | env, check=True, timeout=120)


def _in_tree() -> set[Path]:
    return set((PACKAGE / "__pycache__").glob("*.nb[ic]"))


def test_kernels_cache_in_the_user_cache_folder(tmp_path: Path) -> None:
    before = _in_tree()
    _compile_with({"XDG_CACHE_HOME": str(tmp_path)})
    cached = list((tmp_path / "fleet-elevator-broker" / "numba").rglob("*_pair_statistics*"))
    assert any(p.suffix == ".nbi" for p in cached)
    assert _in_tree() <= before


def test_numba_cache_dir_wins(tmp_path: Path) -> None:
    before = _in_tree()
    _compile_with({"NUMBA_CACHE_DIR": str(tmp_path / "numba"), "XDG_CACHE_HOME": str(tmp_path)})
    assert list((tmp_path / "numba").rglob("*_pair_statistics*.nbi"))
    assert not (tmp_path / "fleet-elevator-broker").exists()
    assert _in_tree() <= before
