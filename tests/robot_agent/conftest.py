"""Shared fixtures: the example site's typical floor, its simulated map and its search grid.

Built once per session (a survey of ~150 simulated scans and a 5-million-cell grid: a few
seconds), always from the same seeds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robot_agent.nearest import NearestPointGrid, build_nearest_grid
from robot_agent.pointmap import PointMap
from robot_agent.survey import FloorScene, build_survey_map, floor_scene
from site_model import Site, load_site

REPO = Path(__file__).resolve().parents[2]
SITE_FILE = REPO / "examples" / "paper-building" / "site.yaml"
WP_E1 = np.array([16.0, 1.8, np.pi / 2])


@pytest.fixture(scope="session")
def site() -> Site:
    return load_site(SITE_FILE)


@pytest.fixture(scope="session")
def scene(site: Site) -> FloorScene:
    return floor_scene(site, "1")


@pytest.fixture(scope="session")
def floor_map(scene: FloorScene) -> PointMap:
    return build_survey_map(scene, resolution_m=0.02, seed=0)


@pytest.fixture(scope="session")
def grid(floor_map: PointMap) -> NearestPointGrid:
    return build_nearest_grid(floor_map)
