"""The paper's Sections 4.1 and 4.2 in simulation: the robot stands at WP-E1 while the door of
E1 closes, opens and closes again; each scan is localised by ICP (from the previous estimate,
as a running robot does) and read by the door detector. The detector places the scan with a
second ICP that leaves the door zone out (`ignore`), so the moving door cannot shift the
rectangles it is read in.

Recorded per scan: active points and mean inlier distance (paper Figures 9, 10), the pose
(Figure 11), the door state read and debounced against the emulated truth (Figure 12).
`write_door_report` draws the figures (PNG) and a markdown table beside the paper's figures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robot_agent.door_state import Debounced, DoorState, debounce, read_door
from robot_agent.icp import IcpConfig, localise
from robot_agent.lidar_sim import simulate_scan
from robot_agent.nearest import build_nearest_grid
from robot_agent.scan import UTM_30LX, points_in_sensor
from robot_agent.se2 import transform_points, wrap_angle
from robot_agent.survey import FloorScene, build_survey_map, floor_scene
from site_model import Site

__all__ = ["DoorEvaluation", "door_cycle", "run_door_evaluation", "summary"]

FloatArray = NDArray[np.float64]
DEBOUNCE_FRAMES = 3


@dataclass(frozen=True)
class DoorEvaluation:
    """Per-scan records ``(F,)`` / ``(F, 3)`` of one door cycle, and what is needed to plot."""

    scene: FloorScene
    elevator_id: str
    map_points: FloatArray  # (K, 2)
    truth_pose: FloatArray  # (3,)
    t: FloatArray
    fraction: FloatArray
    truth_state: list[DoorState]
    raw_state: list[DoorState]
    debounced_state: list[DoorState | None]
    active_points: NDArray[np.int64]
    scan_points: NDArray[np.int64]
    mean_inlier_m: FloatArray
    pose: FloatArray  # (F, 3), ICP on the whole scan (as the paper)
    masked_pose: FloatArray  # (F, 3), ICP without the door zone (used by the door detector)
    ok: NDArray[np.bool_]
    lost_reasons: list[str]  # one per scan flagged lost by the whole-scan ICP
    snapshots: dict[DoorState, FloatArray]  # a scan in the map frame per stage, (N, 2)


def door_cycle(
    open_s: float, dwell_s: float, close_s: float, rate_hz: float
) -> tuple[FloatArray, FloatArray]:
    """Times and door fractions ``(F,)``: closed 2 s, opening, open `dwell_s`, closing, closed 2 s
    (the paper's sequence: closed, opening, closing, closed)."""
    knots_t = np.cumsum([0.0, 2.0, open_s, dwell_s, close_s, 2.0])
    knots_f = np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0])
    t = np.arange(0.0, knots_t[-1], 1.0 / rate_hz)
    return t, np.interp(t, knots_t, knots_f)


def run_door_evaluation(
    site: Site,
    *,
    floor: str = "1",
    elevator_id: str = "E1",
    rate_hz: float = 10.0,
    seed: int = 0,
    config: IcpConfig = IcpConfig(),  # noqa: B008 (frozen)
) -> DoorEvaluation:
    """Simulate the door cycle of `elevator_id` with the robot at its outside waypoint."""
    scene = floor_scene(site, floor)
    elevator = scene.elevator(elevator_id)
    spec_elevator = site.elevator(elevator_id)
    waypoint = site.floor(floor).waypoints[spec_elevator.outside_waypoint]
    truth = np.array([waypoint.x, waypoint.y, waypoint.theta])
    point_map = build_survey_map(scene, seed=seed)
    grid = build_nearest_grid(point_map)
    timing = spec_elevator.timing
    t, fractions = door_cycle(timing.door_open_s, timing.door_dwell_s, timing.door_close_s, rate_hz)
    rng = np.random.default_rng(seed + 1)
    estimate = truth + np.array([0.05, -0.05, np.deg2rad(1.0)])  # a rough first guess
    masked_estimate = estimate
    filtered = Debounced()
    raw, debounced, poses, active, valid, inlier, ok = [], [], [], [], [], [], []
    masked_poses = []
    lost_reasons: list[str] = []
    snapshots: dict[DoorState, FloatArray] = {}
    for fraction in fractions:
        ranges = simulate_scan(
            scene.world, truth, UTM_30LX, door_fractions={elevator_id: fraction}, rng=rng
        )
        points = points_in_sensor(ranges, UTM_30LX)
        result = localise(grid, points, estimate, config)
        if result.ok:
            estimate = result.map_from_sensor
        # the robot's own localiser leaves the door it faces out: the door cannot pull it
        masked = localise(grid, points, masked_estimate, config, ignore=[elevator.door_zone])
        if masked.ok:
            masked_estimate = masked.map_from_sensor
        masked_poses.append(masked.map_from_sensor)
        scan_in_map = transform_points(masked_estimate, points)
        reading = read_door(scan_in_map, elevator)
        filtered = debounce(filtered, reading.state, frames=DEBOUNCE_FRAMES)
        snapshots.setdefault(reading.state, scan_in_map)
        raw.append(reading.state)
        debounced.append(filtered.reported)
        poses.append(result.map_from_sensor)
        active.append(result.active_points)
        valid.append(result.scan_points)
        inlier.append(result.mean_inlier_distance_m)
        ok.append(result.ok)
        if result.lost_reason is not None:
            lost_reasons.append(result.lost_reason.value)
    return DoorEvaluation(
        scene=scene,
        elevator_id=elevator_id,
        map_points=point_map.points_in_map,
        truth_pose=truth,
        t=t,
        fraction=fractions,
        truth_state=[DoorState.from_empty(elevator.empty_rectangles_at(f)) for f in fractions],
        raw_state=raw,
        debounced_state=debounced,
        active_points=np.array(active),
        scan_points=np.array(valid),
        mean_inlier_m=np.array(inlier),
        pose=np.array(poses),
        masked_pose=np.array(masked_poses),
        ok=np.array(ok),
        lost_reasons=lost_reasons,
        snapshots=snapshots,
    )


def summary(evaluation: DoorEvaluation) -> dict[str, float]:
    """The figures the paper reports, from one cycle."""
    e = evaluation
    closed = np.array([s is DoorState.CLOSED for s in e.truth_state])
    opened = np.array([s is DoorState.OPEN for s in e.truth_state])
    error_xy = np.hypot(*(e.pose[:, :2] - e.truth_pose[:2]).T)
    error_theta = np.abs(wrap_angle(e.pose[:, 2] - e.truth_pose[2]))
    settled = _debounce_settled(e.truth_state, DEBOUNCE_FRAMES)
    right = np.array([d is s for d, s in zip(e.debounced_state, e.truth_state, strict=True)])
    lagged = np.array(
        [
            e.debounced_state[i] in set(e.truth_state[max(0, i - DEBOUNCE_FRAMES) : i + 1])
            for i in range(len(e.truth_state))
        ]
    )
    return {
        "scans": float(len(e.t)),
        "beams": float(UTM_30LX.beams),
        "active_closed": float(np.median(e.active_points[closed])),
        "active_open": float(np.median(e.active_points[opened])),
        "valid_closed": float(np.median(e.scan_points[closed])),
        "valid_open": float(np.median(e.scan_points[opened])),
        "inlier_closed_mm": float(np.median(e.mean_inlier_m[closed]) * 1000),
        "inlier_open_mm": float(np.median(e.mean_inlier_m[opened]) * 1000),
        "position_max_error_mm": float(error_xy.max() * 1000),
        "position_range_mm": float(np.hypot(*np.ptp(e.pose[:, :2], axis=0)) * 1000),
        "heading_max_error_deg": float(np.rad2deg(error_theta.max())),
        "heading_range_deg": float(np.rad2deg(np.ptp(np.unwrap(e.pose[:, 2])))),
        "masked_position_max_error_mm": float(
            np.hypot(*(e.masked_pose[:, :2] - e.truth_pose[:2]).T).max() * 1000
        ),
        "masked_heading_max_error_deg": float(
            np.rad2deg(np.abs(wrap_angle(e.masked_pose[:, 2] - e.truth_pose[2])).max())
        ),
        "lost_scans": float(np.count_nonzero(~e.ok)),
        "raw_right": float(
            np.mean([r is s for r, s in zip(e.raw_state, e.truth_state, strict=True)])
        ),
        "debounced_right_settled": float(right[settled].mean()),
        "debounced_right_within_lag": float(lagged[DEBOUNCE_FRAMES - 1 :].mean()),
    }


def _debounce_settled(truth: list[DoorState], frames: int) -> NDArray[np.bool_]:
    """Scans whose truth has not changed in the last `frames` scans."""
    settled = np.zeros(len(truth), dtype=bool)
    for i in range(frames, len(truth)):  # a loop over scans, not points
        settled[i] = len(set(truth[i - frames : i + 1])) == 1
    return settled
