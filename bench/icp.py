"""ICP benchmark: ours (point-to-point, point-to-line, as the robot runs it) beside small_gicp
and Open3D at their best, on the Intel Research Lab log and on the simulated building; then
relocalisation from a last good pose 1 to 3 m off along the corridor.

    OMP_NUM_THREADS=1 .venv/bin/python bench/icp.py [--workload intel|sim|both]
        [--scans 200] [--reloc-trials 1000] [--seed 0]

Workloads (every method gets the same map, scans and initial guesses):

- ``intel``: the Intel log (``../shared/data/radish``): the map is `build_map` of the
  even-numbered scans at their SLAM-corrected poses, voxel 5 cm; the odd-numbered scans (not
  in the map, 180 beams) are localised from the corrected pose + N(0, 10 cm) per axis and
  N(0, 2 deg). Errors are disagreements with the SLAM solution, not survey truth.
- ``sim``: simulated UTM-30LX scans (1081 beams) of the example site's typical floor at random
  poses and door states; the map is the simulated survey at the robot's default voxel (2 cm);
  guesses truth + N(0, 5 cm), N(0, 1 deg); errors against the simulator's truth.

The peers' best configuration (swept here, each row a configuration): the same map as ours
at its own voxel (the old benchmark gave them a 1 cm map of >= 50,000 points: a deeper tree
and more candidates per query), a 0.3 m correspondence distance, and their convergence
thresholds; the most accurate row of each peer is marked "best". small_gicp's KdTree is built
once, outside the timing; Open3D's ``registration_icp`` builds a KDTreeFlann of the map in
every call and offers no way to pass one: its rows are timed as called and the tree build is
reported. Open3D point-to-plane gets our map normals (z = 0): it is point-to-line in 2D.
One thread everywhere: BLAS/OpenMP pinned to 1 before numpy is imported, ``num_threads=1``
for small_gicp. On the Intel log a line says whether the error is convergence or the objective
(`bench_floor`: many guesses per scan, their results' scatter and distance to the reference).
The last line is a ``key=value`` summary.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from robot_agent.icp import IcpConfig, IcpMethod, localise  # noqa: E402
from robot_agent.lidar_sim import simulate_scan  # noqa: E402
from robot_agent.nearest import NearestPointGrid, build_nearest_grid  # noqa: E402
from robot_agent.pointmap import PointMap, build_map  # noqa: E402
from robot_agent.radish import read_carmen_log  # noqa: E402
from robot_agent.relocalise import relocalise  # noqa: E402
from robot_agent.scan import UTM_30LX, points_in_sensor  # noqa: E402
from robot_agent.se2 import wrap_angle  # noqa: E402
from robot_agent.survey import build_survey_map, floor_scene, survey_poses  # noqa: E402
from site_model import load_site  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SITE = REPO / "examples" / "paper-building" / "site.yaml"
INTEL_LOG = REPO.parent / "shared" / "data" / "radish" / "intel-corrected.log.gz"
GATE_M = 0.3


@dataclass
class Workload:
    name: str
    point_map: PointMap
    scans: list[np.ndarray]
    truths: np.ndarray
    guesses: np.ndarray
    beams: int


def sim_workload(n: int, seed: int) -> Workload:
    scene = floor_scene(load_site(SITE), "1")
    point_map = build_survey_map(scene, resolution_m=0.02, seed=seed)
    rng = np.random.default_rng(seed + 1)
    path = survey_poses(scene.geometry.survey_path, 0.1)
    picks = path[rng.integers(0, path.shape[0], n)]
    truths = picks + np.column_stack(
        (rng.uniform(-0.2, 0.2, (n, 2)), rng.uniform(-np.pi, np.pi, n))
    )
    scans = [
        points_in_sensor(
            simulate_scan(scene.world, t, UTM_30LX, door_fractions={"E1": rng.random()}, rng=rng),
            UTM_30LX,
        )
        for t in truths
    ]
    guesses = truths + rng.normal(size=(n, 3)) * [0.05, 0.05, np.deg2rad(1.0)]
    return Workload("sim", point_map, scans, truths, guesses, UTM_30LX.beams)


def intel_workload(seed: int) -> Workload:
    log = read_carmen_log(INTEL_LOG)
    clouds = [points_in_sensor(r, log.spec) for r in log.ranges]
    even, odd = np.arange(0, len(log), 2), np.arange(1, len(log), 2)
    point_map = build_map([clouds[i] for i in even], log.map_from_laser[even], resolution_m=0.05)
    rng = np.random.default_rng(seed + 1)
    truths = log.map_from_laser[odd]
    guesses = truths + rng.normal(size=(odd.shape[0], 3)) * [0.1, 0.1, np.deg2rad(2.0)]
    return Workload("intel", point_map, [clouds[i] for i in odd], truths, guesses, log.spec.beams)


def _matrix(pose: np.ndarray) -> np.ndarray:
    c, s = np.cos(pose[2]), np.sin(pose[2])
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:2, 3] = pose[:2]
    return m


def _pose(matrix: np.ndarray) -> np.ndarray:
    return np.array([matrix[0, 3], matrix[1, 3], np.arctan2(matrix[1, 0], matrix[0, 0])])


Solver = Callable[[int, np.ndarray], np.ndarray]


def run(name: str, solve: Solver, w: Workload) -> dict:
    for k in range(min(5, len(w.scans))):  # warm-up
        solve(k, w.guesses[k])
    seconds, pos, head = [], [], []
    for k, (truth, guess) in enumerate(zip(w.truths, w.guesses, strict=True)):
        start = time.perf_counter()
        estimate = solve(k, guess)
        seconds.append(time.perf_counter() - start)
        pos.append(np.hypot(*(estimate[:2] - truth[:2])))
        head.append(abs(wrap_angle(estimate[2] - truth[2])))
    ms = np.array(seconds) * 1000
    return {
        "name": name,
        "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "median_err_mm": float(np.median(pos) * 1000),
        "p95_err_mm": float(np.percentile(pos, 95) * 1000),
        "median_err_deg": float(np.rad2deg(np.median(head))),
    }


def ours(w: Workload, grid: NearestPointGrid) -> list[dict]:
    p2p = IcpConfig(method=IcpMethod.POINT_TO_POINT, max_see_through=None)
    p2l = IcpConfig(method=IcpMethod.POINT_TO_LINE, max_see_through=None)
    rows = []
    for name, config in (
        ("ours, point-to-point (ICP only)", p2p),
        ("ours, point-to-line (ICP only)", p2l),
        ("ours, as the robot runs it (point-to-line, every check)", IcpConfig()),
    ):
        localise(grid, w.scans[0], w.guesses[0], config)  # compiles, or loads numba's cache
        rows.append(
            run(name, lambda k, g, c=config: localise(grid, w.scans[k], g, c).map_from_sensor, w)
        )
        if name.startswith("ours, as the robot"):
            oks = [localise(grid, s, g).ok for s, g in zip(w.scans, w.guesses, strict=True)]
            rows[-1]["ok"] = float(np.mean(oks))
    return rows


def small_gicp_rows(w: Workload, xyz: np.ndarray, notes: list[str]) -> list[dict]:
    try:
        import small_gicp
    except ImportError:
        notes.append("small_gicp not installed (pip install -e .[bench])")
        return []
    target = small_gicp.PointCloud(xyz)
    start = time.perf_counter()
    tree = small_gicp.KdTree(target, num_threads=1)
    notes.append(
        f"small_gicp KdTree of the {w.name} map built in "
        f"{1000 * (time.perf_counter() - start):.1f} ms, once"
    )
    sources = [small_gicp.PointCloud(np.column_stack((s, np.zeros(len(s))))) for s in w.scans]
    rows = []
    for label, iterations, rot_eps, trans_eps in (
        ("defaults: eps 0.1 deg / 1 mm, 20 it", 20, np.deg2rad(0.1), 1e-3),
        ("eps 1e-4 rad / 0.1 mm, 60 it", 60, 1e-4, 1e-4),
    ):

        def solve(k: int, guess: np.ndarray, it=iterations, re=rot_eps, te=trans_eps) -> np.ndarray:
            result = small_gicp.align(
                target,
                sources[k],
                tree,
                init_T_target_source=_matrix(guess),
                registration_type="ICP",
                max_correspondence_distance=GATE_M,
                num_threads=1,
                max_iterations=it,
                rotation_epsilon=re,
                translation_epsilon=te,
            )
            return _pose(result.T_target_source)

        rows.append(run(f"small_gicp ICP ({label})", solve, w))
    return _mark_best(rows)


def open3d_rows(w: Workload, xyz: np.ndarray, grid: NearestPointGrid, notes: list[str]):
    try:
        import open3d as o3d
    except ImportError:
        notes.append("open3d not installed (pip install -e .[bench])")
        return []
    reg = o3d.pipelines.registration
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    normals = np.column_stack((grid.normals[:-1], np.zeros(len(xyz))))
    target.normals = o3d.utility.Vector3dVector(normals)
    builds = []
    for _ in range(5):
        start = time.perf_counter()
        o3d.geometry.KDTreeFlann(target)
        builds.append(time.perf_counter() - start)
    build_ms = 1000 * float(np.median(builds))
    notes.append(
        f"Open3D builds a KDTreeFlann of the {w.name} map in every call: "
        f"{build_ms:.2f} ms (median of 5), inside its rows"
    )
    sources = [
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.column_stack((s, np.zeros(len(s))))))
        for s in w.scans
    ]
    rows = []
    point, plane = (
        reg.TransformationEstimationPointToPoint,
        reg.TransformationEstimationPointToPlane,
    )
    for label, estimation, rel in (
        ("point-to-point, rel 1e-6", point(), 1e-6),
        ("point-to-plane with our normals, rel 1e-6", plane(), 1e-6),
    ):
        criteria = reg.ICPConvergenceCriteria(
            relative_fitness=rel, relative_rmse=rel, max_iteration=60
        )

        def solve(k: int, guess: np.ndarray, e=estimation, c=criteria) -> np.ndarray:
            result = reg.registration_icp(sources[k], target, GATE_M, _matrix(guess), e, c)
            return _pose(np.asarray(result.transformation))

        rows.append(run(f"Open3D ICP ({label})", solve, w))
    return _mark_best(rows)


def _mark_best(rows: list[dict]) -> list[dict]:
    if rows:
        best = min(rows, key=lambda r: (round(r["median_err_mm"], 1), r["median_ms"]))
        best["name"] += " **best**"
        best["best"] = True
    return rows


def bench_workload(w: Workload) -> tuple[list[dict], NearestPointGrid]:
    start = time.perf_counter()
    grid = build_nearest_grid(w.point_map)
    notes = [
        f"our nearest-point grid {grid.shape[0]}x{grid.shape[1]} and free-space grid "
        f"built in {time.perf_counter() - start:.1f} s, once"
    ]
    xyz = np.column_stack((w.point_map.points_in_map, np.zeros(len(w.point_map))))
    rows = ours(w, grid) + small_gicp_rows(w, xyz, notes) + open3d_rows(w, xyz, grid, notes)
    robot = rows[2]
    print(
        f"\n### {w.name}: {len(w.scans)} scans x {w.beams} beams "
        f"({np.median([len(s) for s in w.scans]):.0f} returns, median); map: "
        f"{len(w.point_map)} points (voxel {w.point_map.resolution_m} m); gate {GATE_M} m; "
        "1 thread\n"
    )
    print(
        "| method | median ms | p95 ms | x robot (median) | median err mm | p95 err mm "
        "| median err deg |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['name']} | {r['median_ms']:.3f} | {r['p95_ms']:.3f} | "
            f"{r['median_ms'] / robot['median_ms']:.1f} | {r['median_err_mm']:.1f} | "
            f"{r['p95_err_mm']:.1f} | {r['median_err_deg']:.3f} |"
        )
    print(f"\n- as the robot runs it, {robot['ok']:.1%} of the scans are trusted")
    for note in notes:
        print(f"- {note}")
    return rows, grid


def bench_floor(w: Workload, grid: NearestPointGrid, seed: int, starts: int = 16) -> dict:
    """Is the error convergence or the objective? Every 3rd scan from `starts` guesses (the
    workload's noise): the per-scan median result's distance to the reference (the objective's
    minimum against it), the results' scatter about that median, and ICP started AT it."""
    rng = np.random.default_rng(seed + 3)
    sigma = np.std(w.guesses - w.truths, axis=0)
    bias, scatter, at_truth = [], [], []
    for k in range(0, len(w.scans), 3):
        guesses = w.truths[k] + rng.normal(size=(starts, 3)) * sigma
        ends = np.array([localise(grid, w.scans[k], g).map_from_sensor for g in guesses])
        middle = np.median(ends, axis=0)
        bias.append(np.hypot(*(middle[:2] - w.truths[k, :2])))
        scatter.append(np.median(np.hypot(*(ends[:, :2] - middle[:2]).T)))
        at = localise(grid, w.scans[k], w.truths[k]).map_from_sensor
        at_truth.append(np.hypot(*(at[:2] - w.truths[k, :2])))
    out = {k: 1000 * float(np.median(v)) for k, v in
           (("bias_mm", bias), ("scatter_mm", scatter), ("at_truth_mm", at_truth))}  # fmt: skip
    print(
        f"- {w.name}, robot defaults, every 3rd scan from {starts} guesses each: the median "
        f"result is {out['bias_mm']:.1f} mm from the reference (median over scans), the "
        f"results scatter {out['scatter_mm']:.1f} mm about it; started at the reference, "
        f"{out['at_truth_mm']:.1f} mm"
    )
    return out


def bench_relocalise(trials: int, seed: int) -> dict:
    """Last good pose 1 to 3 m off along the corridor (plus N(0, 10 cm), N(0, 5 deg))."""
    scene = floor_scene(load_site(SITE), "1")
    grid = build_nearest_grid(build_survey_map(scene, resolution_m=0.02, seed=seed))
    rng = np.random.default_rng(seed + 2)
    outcomes = {"right": 0, "wrong": 0, "refused": 0}
    seconds = []
    for _ in range(trials):
        truth = np.array([rng.uniform(3, 27), rng.uniform(0.8, 2.2), rng.uniform(-np.pi, np.pi)])
        off = rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 3.0)
        last_good = truth + np.array([off, rng.normal(0, 0.1), np.deg2rad(rng.normal(0, 5))])
        doors = {"E1": rng.random(), "E2": rng.random()}
        ranges = simulate_scan(scene.world, truth, UTM_30LX, door_fractions=doors, rng=rng)
        outcome = relocalise(grid, points_in_sensor(ranges, UTM_30LX), last_good=last_good)
        seconds.append(outcome.seconds)
        if not outcome.ok:
            outcomes["refused"] += 1
            continue
        est = outcome.map_from_sensor
        right = (
            np.hypot(*(est[:2] - truth[:2])) < 0.05 and abs(wrap_angle(est[2] - truth[2])) < 0.02
        )
        outcomes["right" if right else "wrong"] += 1
    ms = np.array(seconds) * 1000
    print(
        f"\n### relocalisation (sim, typical floor): {trials} trials, last good pose 1-3 m off "
        "along the corridor\n"
    )
    print("| accepted, right (< 5 cm, 1.1 deg) | accepted, wrong | refused | median ms | p95 ms |")
    print("|---|---|---|---|---|")
    print(
        f"| {outcomes['right']} | {outcomes['wrong']} | {outcomes['refused']} | "
        f"{np.median(ms):.1f} | {np.percentile(ms, 95):.1f} |"
    )
    return {**outcomes, "median_ms": float(np.median(ms))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workload", choices=("intel", "sim", "both"), default="both")
    parser.add_argument("--scans", type=int, default=200, help="simulated scans")
    parser.add_argument("--reloc-trials", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    summary: dict[str, str] = {"threads": "1"}
    workloads = []
    if args.workload in ("intel", "both"):
        if INTEL_LOG.is_file():
            workloads.append(intel_workload(args.seed))
        else:
            print(f"- the Intel log is not at {INTEL_LOG}: skipped")
    if args.workload in ("sim", "both"):
        workloads.append(sim_workload(args.scans, args.seed))
    for w in workloads:
        rows, grid = bench_workload(w)
        if w.name == "intel":
            floor = bench_floor(w, grid, args.seed)
            summary |= {f"intel_floor_{k}": f"{v:.1f}" for k, v in floor.items()}
        robot, line = rows[2], rows[1]
        summary[f"{w.name}_robot_median_ms"] = f"{robot['median_ms']:.3f}"
        summary[f"{w.name}_robot_err_mm"] = f"{robot['median_err_mm']:.1f}"
        summary[f"{w.name}_p2l_err_mm"] = f"{line['median_err_mm']:.1f}"
        summary[f"{w.name}_p2l_err_deg"] = f"{line['median_err_deg']:.3f}"
        best = [r for r in rows if r.get("best")]
        if best:
            peer = min(best, key=lambda r: r["median_err_mm"])
            summary[f"{w.name}_best_peer_err_mm"] = f"{peer['median_err_mm']:.1f}"
            summary[f"{w.name}_best_peer_err_deg"] = f"{peer['median_err_deg']:.3f}"
        sg = [r for r in best if r["name"].startswith("small_gicp")]
        if sg:
            summary[f"{w.name}_speedup_vs_small_gicp_best"] = (
                f"{sg[0]['median_ms'] / robot['median_ms']:.1f}"
            )
    if args.reloc_trials > 0:
        reloc = bench_relocalise(args.reloc_trials, args.seed)
        summary |= {
            f"reloc_{k}": f"{v:.1f}" if isinstance(v, float) else str(v) for k, v in reloc.items()
        }
    print("\n" + " ".join(f"{k}={v}" for k, v in summary.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
