"""A real-data check on a Radish CARMEN log (the Intel Research Lab, pose-corrected).

The map is built from the even-numbered scans at their corrected poses; the odd-numbered scans,
which are not in the map, are localised by ICP from their corrected poses perturbed by seeded
noise, and the result is compared with the corrected pose. The corrected poses are a SLAM
result, not survey ground truth: the "error" is the disagreement with that SLAM solution.

The localiser runs as the robot runs it: its default configuration (`IcpConfig()`, every
check on, the see-through check on the map's free-space grid built from the even scans' rays)
on the default nearest-point grid; `RadishEvaluation.checks` says which checks were on. The
guess is the localiser's motion prior (10 cm: the perturbation), kept along a degenerate
direction (`robot_agent.icp`): such a scan is tracked ("ok, degenerate"), lost by the old rule.
A scan ICP loses is handed to relocalisation around the guess, as the robot does
(`robot_agent.relocalise`: accepted only when a pose wins clearly); `recovered` counts those.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from robot_agent.icp import IcpConfig, describe_checks, localise
from robot_agent.nearest import build_nearest_grid
from robot_agent.pointmap import PointMap, build_map
from robot_agent.radish import read_carmen_log
from robot_agent.relocalise import relocalise
from robot_agent.scan import points_in_sensor
from robot_agent.se2 import wrap_angle

__all__ = ["RadishEvaluation", "radish_summary", "run_radish_evaluation"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class RadishEvaluation:
    """Per localised scan ``(S,)``: errors against the corrected pose, outcome, effort."""

    point_map: PointMap
    reference: FloatArray  # (S, 3) corrected poses
    estimate: FloatArray  # (S, 3)
    position_error_m: FloatArray
    heading_error_rad: FloatArray
    ok: NDArray[np.bool_]
    reasons: Counter[str]
    active_fraction: FloatArray
    iterations: NDArray[np.int64]
    seconds: FloatArray
    perturbation: tuple[float, float]  # (m, rad), standard deviations of the initial guess
    checks: tuple[str, ...] = ()  # the localiser's checks, in words (`describe_checks`)
    beams: int = 0  # of the log's laser
    degenerate: NDArray[np.bool_] | None = None  # ICP ok with the prior kept along a direction
    recovered: NDArray[np.bool_] | None = None  # lost by ICP, then relocalised


def run_radish_evaluation(
    log_path: str | Path,
    *,
    scans: int | None = None,
    seed: int = 0,
    perturbation_m: float = 0.1,
    perturbation_rad: float = np.deg2rad(2.0),
    map_resolution_m: float = 0.05,
    cell_m: float = 0.01,
    config: IcpConfig = IcpConfig(),  # noqa: B008 (frozen)
) -> RadishEvaluation:
    """Localise up to `scans` odd-numbered scans (evenly spread; all when None)."""
    log = read_carmen_log(log_path)
    clouds = [points_in_sensor(r, log.spec) for r in log.ranges]
    even = np.arange(0, len(log), 2)
    point_map = build_map(
        [clouds[i] for i in even],
        log.map_from_laser[even],
        resolution_m=map_resolution_m,
        source=f"{Path(log_path).name}: {even.shape[0]} even-numbered scans at corrected poses",
    )
    grid = build_nearest_grid(point_map, cell_m=cell_m)
    odd = np.arange(1, len(log), 2)
    if scans is not None and scans < odd.shape[0]:
        odd = odd[np.linspace(0, odd.shape[0] - 1, scans).round().astype(int)]
    rng = np.random.default_rng(seed)
    noise = rng.normal(size=(odd.shape[0], 3)) * [perturbation_m, perturbation_m, perturbation_rad]
    estimates, ok, active, iterations, seconds, degenerate, recovered = [], [], [], [], [], [], []
    reasons: Counter[str] = Counter()
    for i, offset in zip(odd, noise, strict=True):  # one ICP per scan
        start = time.perf_counter()
        result = localise(grid, clouds[i], log.map_from_laser[i] + offset, config)
        seconds.append(time.perf_counter() - start)
        pose, back = result.map_from_sensor, False
        if not result.ok:  # the robot relocalises around its guess
            outcome = relocalise(grid, clouds[i], last_good=log.map_from_laser[i] + offset)
            back = outcome.ok
            pose = outcome.map_from_sensor if outcome.map_from_sensor is not None else pose
        estimates.append(pose)
        recovered.append(back)
        degenerate.append(result.ok and result.degenerate)
        ok.append(result.ok)
        ok_label = "ok, degenerate (prior kept)" if result.degenerate else "ok"
        reasons[result.lost_reason.value if result.lost_reason else ok_label] += 1
        active.append(result.active_points / max(1, result.scan_points))
        iterations.append(result.iterations)
    estimate = np.array(estimates)
    reference = log.map_from_laser[odd]
    return RadishEvaluation(
        point_map=point_map,
        reference=reference,
        estimate=estimate,
        position_error_m=np.hypot(*(estimate[:, :2] - reference[:, :2]).T),
        heading_error_rad=np.abs(wrap_angle(estimate[:, 2] - reference[:, 2])),
        ok=np.array(ok),
        reasons=reasons,
        active_fraction=np.array(active),
        iterations=np.array(iterations),
        seconds=np.array(seconds),
        perturbation=(perturbation_m, perturbation_rad),
        checks=tuple(describe_checks(grid, config)),
        beams=log.spec.beams,
        degenerate=np.array(degenerate),
        recovered=np.array(recovered),
    )


def radish_summary(evaluation: RadishEvaluation) -> dict[str, float]:
    e = evaluation
    ok = e.ok
    degen = e.degenerate if e.degenerate is not None else np.zeros_like(ok)
    recovered = e.recovered if e.recovered is not None else np.zeros_like(ok)
    pos_mm, head_deg = e.position_error_m * 1000, np.rad2deg(e.heading_error_rad)
    out = {
        "scans": float(ok.shape[0]),
        "map_points": float(len(e.point_map)),
        "ok_fraction": float(ok.mean()),
        "lost_old_rule": float((~ok | degen).mean()),  # degenerate counted as lost
        "lost_icp": float((~ok).mean()),
        "lost_after_relocalisation": float((~ok & ~recovered).mean()),
        "degenerate_tracked": float(degen.sum()),
        "median_ms": float(np.median(e.seconds) * 1000),
    }
    for name, values in (("position_mm", pos_mm), ("heading_deg", head_deg)):
        for label, sel in (
            ("ok", ok),
            ("ok_not_degenerate", ok & ~degen),
            ("degenerate", degen),
            ("recovered", recovered),
            ("all", np.ones_like(ok)),
        ):
            v = values[sel]
            if v.size:
                out[f"{name}_{label}_median"] = float(np.median(v))
                out[f"{name}_{label}_p90"] = float(np.percentile(v, 90))
                out[f"{name}_{label}_max"] = float(v.max())
    return out
