"""Simulated surveys: the floors of a site as worlds, and their maps built from survey scans.

A floor map is made the way the paper made its map (Section 2.3): a robot drives the floor's
``survey_path`` with the elevator doors open, and its scans are merged in the map frame and
voxel-filtered. Here the scans are simulated (`robot_agent.lidar_sim`, with the laser's noise)
and registered with the survey's true poses, so the map has the sensor's noise but no drift.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robot_agent.elevator_geometry import ElevatorGeometry, elevator_geometry
from robot_agent.geometry import FloorGeometry, load_geometry
from robot_agent.lidar_sim import World, simulate_scan
from robot_agent.pointmap import PointMap, build_map
from robot_agent.scan import UTM_30LX, LaserSpec, points_in_sensor
from site_model import Site

__all__ = ["FloorScene", "build_survey_map", "floor_scene", "survey_poses"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FloorScene:
    """One floor of a site, ready to simulate: its geometry, elevators and world."""

    floor: str
    geometry: FloorGeometry
    elevators: tuple[ElevatorGeometry, ...]
    world: World

    def elevator(self, elevator_id: str) -> ElevatorGeometry:
        for elevator in self.elevators:
            if elevator.elevator_id == elevator_id:
                return elevator
        raise KeyError(elevator_id)


def floor_scene(site: Site, floor_name: str) -> FloorScene:
    """The scene of `floor_name`; its geometry file must be set in the site file."""
    floor = site.floor(floor_name)
    if floor.geometry is None:
        raise ValueError(f"floor {floor_name!r} has no geometry file in the site file")
    geometry = load_geometry(site.resolve(floor.geometry))
    elevators = tuple(elevator_geometry(e, floor) for e in site.elevators if floor_name in e.floors)
    return FloorScene(floor_name, geometry, elevators, World.of_floor(geometry, elevators))


def survey_poses(path: FloatArray, step_m: float = 0.25) -> FloatArray:
    """Poses ``(Q, 3)`` every `step_m` along a polyline ``(P, 2)``, heading along travel."""
    legs = np.diff(path, axis=0)  # (P-1, 2)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    legs, starts, lengths = legs[lengths > 0], path[:-1][lengths > 0], lengths[lengths > 0]
    counts = np.maximum(1, np.ceil(lengths / step_m).astype(int))
    leg = np.repeat(np.arange(lengths.shape[0]), counts)
    along = (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)) / counts[leg]
    xy = starts[leg] + legs[leg] * along[:, None]
    heading = np.arctan2(legs[leg, 1], legs[leg, 0])
    return np.column_stack((xy, heading))


def build_survey_map(
    scene: FloorScene,
    *,
    resolution_m: float = 0.02,
    spec: LaserSpec = UTM_30LX,
    step_m: float = 0.25,
    seed: int = 0,
) -> PointMap:
    """The floor's map from simulated scans along its survey path, elevator doors open."""
    if scene.geometry.survey_path.shape[0] < 2:
        raise ValueError(f"floor {scene.floor!r}: the geometry has no survey_path")
    rng = np.random.default_rng(seed)
    poses = survey_poses(scene.geometry.survey_path, step_m)
    doors_open = {e.elevator_id: 1.0 for e in scene.elevators}
    scans = [
        points_in_sensor(
            simulate_scan(scene.world, p, spec, door_fractions=doors_open, rng=rng), spec
        )
        for p in poses
    ]
    source = (
        f"simulated survey of floor {scene.floor}: {len(poses)} scans every {step_m} m, "
        f"doors open, seed {seed}"
    )
    return build_map(scans, poses, resolution_m=resolution_m, source=source)
