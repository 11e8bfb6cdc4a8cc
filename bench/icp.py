"""ICP benchmark: ours beside small_gicp and Open3D point-to-point ICP on the same scans.

    OMP_NUM_THREADS=1 .venv/bin/python bench/icp.py [--scans 200] [--map-resolution 0.01]

Every method gets the same simulated UTM-30LX scans (1081 beams) of the example site's typical
floor at random poses with random door states, the same map (the simulated survey, voxel
filtered to >= 50,000 points), the same initial guesses (truth + N(0, 5 cm), N(0, 1 deg)), the
same correspondence distance (0.3 m, one gate for every method) and up to 60 iterations. One
thread everywhere: BLAS/OpenMP pinned to 1 through the environment before numpy is imported,
``num_threads=1`` for small_gicp. Each method's map structure (our nearest-point grid,
small_gicp's KdTree) is built once, outside the timing, and our numba kernel is compiled (or
loaded from its cache) before it. Open3D's ``registration_icp`` builds a KDTreeFlann of the
target inside every call and offers no way to pass one: its time is reported as measured and,
as ``open3d_median_ms``, net of the separately timed tree build. The last line is a
``key=value`` summary.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from robot_agent.icp import IcpConfig, localise  # noqa: E402
from robot_agent.lidar_sim import simulate_scan  # noqa: E402
from robot_agent.nearest import build_nearest_grid  # noqa: E402
from robot_agent.scan import UTM_30LX, points_in_sensor  # noqa: E402
from robot_agent.se2 import wrap_angle  # noqa: E402
from robot_agent.survey import build_survey_map, floor_scene, survey_poses  # noqa: E402
from site_model import load_site  # noqa: E402

SITE = Path(__file__).resolve().parents[1] / "examples" / "paper-building" / "site.yaml"
GATE_M = 0.3
MAX_ITERATIONS = 60


def _matrix(pose: np.ndarray) -> np.ndarray:
    c, s = np.cos(pose[2]), np.sin(pose[2])
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:2, 3] = pose[:2]
    return m


def _pose(matrix: np.ndarray) -> np.ndarray:
    return np.array([matrix[0, 3], matrix[1, 3], np.arctan2(matrix[1, 0], matrix[0, 0])])


def make_workload(n: int, resolution: float, seed: int):
    site = load_site(SITE)
    scene = floor_scene(site, "1")
    point_map = build_survey_map(scene, resolution_m=resolution, seed=seed)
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
    return point_map, scans, truths, guesses


def run(name: str, solve: Callable[[np.ndarray, np.ndarray], np.ndarray], scans, truths, guesses):
    for k in range(min(5, len(scans))):  # warm-up
        solve(scans[k], guesses[k])
    seconds, pos, head = [], [], []
    for scan, truth, guess in zip(scans, truths, guesses, strict=True):
        start = time.perf_counter()
        estimate = solve(scan, guess)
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=200)
    parser.add_argument("--map-resolution", type=float, default=0.01)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    point_map, scans, truths, guesses = make_workload(args.scans, args.map_resolution, args.seed)
    map_xyz = np.column_stack((point_map.points_in_map, np.zeros(len(point_map))))
    results = []

    start = time.perf_counter()
    grid = build_nearest_grid(point_map)
    grid_s = time.perf_counter() - start
    start = time.perf_counter()
    localise(grid, scans[0], guesses[0])  # compiles the ICP kernel, or loads numba's cache
    compile_s = time.perf_counter() - start
    same_gate = IcpConfig(
        max_correspondence_m=GATE_M,
        final_correspondence_m=GATE_M,
        max_iterations=MAX_ITERATIONS,
        max_see_through=None,  # like for like: the peers have no free-space check
    )
    results.append(
        run(
            "ours, ICP only (one 0.3 m gate, no see-through check)",
            lambda s, g: localise(grid, s, g, same_gate).map_from_sensor,
            scans,
            truths,
            guesses,
        )
    )
    results.append(
        run(
            "ours, as the robot runs it (0.3 then 0.1 m gate, see-through check)",
            lambda s, g: localise(grid, s, g).map_from_sensor,
            scans,
            truths,
            guesses,
        )
    )
    notes = [
        f"our nearest-point grid: {grid.shape[0]}x{grid.shape[1]} cells, built in "
        f"{grid_s:.1f} s, once",
        f"our compiled ICP kernel (numba) ready in {compile_s:.1f} s (compiled, or loaded from "
        "its cache), once, before the timing",
    ]

    try:
        import small_gicp

        target = small_gicp.PointCloud(map_xyz)
        start = time.perf_counter()
        tree = small_gicp.KdTree(target, num_threads=1)
        notes.append(
            f"small_gicp KdTree built in {1000 * (time.perf_counter() - start):.0f} ms, once"
        )
        sources = {
            id(s): small_gicp.PointCloud(np.column_stack((s, np.zeros(len(s))))) for s in scans
        }

        def small(scan: np.ndarray, guess: np.ndarray) -> np.ndarray:
            result = small_gicp.align(
                target,
                sources[id(scan)],
                tree,
                init_T_target_source=_matrix(guess),
                registration_type="ICP",
                max_correspondence_distance=GATE_M,
                num_threads=1,
                max_iterations=MAX_ITERATIONS,
                rotation_epsilon=1e-4,
                translation_epsilon=1e-4,
            )
            return _pose(result.T_target_source)

        results.append(run("small_gicp ICP (KdTree prebuilt)", small, scans, truths, guesses))
    except ImportError:
        notes.append("small_gicp not installed (pip install -e .[bench])")

    try:
        import open3d as o3d

        reg = o3d.pipelines.registration
        o3d_target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(map_xyz))
        builds = []
        for _ in range(5):
            start = time.perf_counter()
            o3d.geometry.KDTreeFlann(o3d_target)
            builds.append(time.perf_counter() - start)
        build_ms = 1000 * float(np.median(builds))
        o3d_sources = {
            id(s): o3d.geometry.PointCloud(
                o3d.utility.Vector3dVector(np.column_stack((s, np.zeros(len(s)))))
            )
            for s in scans
        }
        criteria = reg.ICPConvergenceCriteria(
            relative_fitness=1e-7, relative_rmse=1e-7, max_iteration=MAX_ITERATIONS
        )

        def open3d(scan: np.ndarray, guess: np.ndarray) -> np.ndarray:
            result = reg.registration_icp(
                o3d_sources[id(scan)],
                o3d_target,
                GATE_M,
                _matrix(guess),
                reg.TransformationEstimationPointToPoint(),
                criteria,
            )
            return _pose(np.asarray(result.transformation))

        o3d_result = run("Open3D ICP (as called)", open3d, scans, truths, guesses)
        net = dict(
            o3d_result,
            name="Open3D ICP, net of its tree build",
            median_ms=o3d_result["median_ms"] - build_ms,
            p95_ms=o3d_result["p95_ms"] - build_ms,
        )
        results += [o3d_result, net]
        notes.append(
            f"Open3D builds a KDTreeFlann of the map in every call: {build_ms:.1f} ms "
            "(median of 5 builds), subtracted in the 'net' row"
        )
    except ImportError:
        notes.append("open3d not installed (pip install -e .[bench])")

    ours = results[0]
    print(
        f"scans: {len(scans)} x {UTM_30LX.beams} beams ({np.median([len(s) for s in scans]):.0f}"
        f" returns, median); map: {len(point_map)} points (voxel {args.map_resolution} m); "
        f"gate {GATE_M} m; <= {MAX_ITERATIONS} iterations; 1 thread"
    )
    print(
        "| method | median ms | p95 ms | x ours (median) | median err mm | p95 err mm "
        "| median err deg |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in results:
        print(
            f"| {r['name']} | {r['median_ms']:.3f} | {r['p95_ms']:.3f} | "
            f"{r['median_ms'] / ours['median_ms']:.1f} | {r['median_err_mm']:.1f} | "
            f"{r['p95_err_mm']:.1f} | {r['median_err_deg']:.3f} |"
        )
    for note in notes:
        print(f"- {note}")
    by = {r["name"]: r for r in results}
    sg = by.get("small_gicp ICP (KdTree prebuilt)")
    o3 = by.get("Open3D ICP, net of its tree build")
    summary = {
        "scan_points": UTM_30LX.beams,
        "map_points": len(point_map),
        "ours_median_ms": f"{ours['median_ms']:.3f}",
        "ours_p95_ms": f"{ours['p95_ms']:.3f}",
        "small_gicp_median_ms": f"{sg['median_ms']:.3f}" if sg else "nan",
        "open3d_median_ms": f"{o3['median_ms']:.3f}" if o3 else "nan",
        "speedup_vs_small_gicp": f"{sg['median_ms'] / ours['median_ms']:.1f}" if sg else "nan",
        "ours_median_err_mm": f"{ours['median_err_mm']:.2f}",
        "small_gicp_median_err_mm": f"{sg['median_err_mm']:.2f}" if sg else "nan",
        "open3d_median_err_mm": f"{o3['median_err_mm']:.2f}" if o3 else "nan",
        "threads": 1,
    }
    print(" ".join(f"{k}={v}" for k, v in summary.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
