"""Cost per scan of one simulated robot's senses (`robot_agent.senses`), to size the demo:
how many robots one core can run at 10 Hz, at a given simulation speed-up.

    OMP_NUM_THREADS=1 .venv/bin/python bench/senses.py [--scans 300] [--seed 0] [--speedup 1 5 10]

First the floor maps of the example site (`FloorMaps.prepare`): surveyed, then loaded from a
disk cache in a second process's place. Then, per scenario, each part of `Senses.step` timed
on its own over the same scans (milliseconds per scan, after a warm-up of 10 scans that
loads the compiled kernels): the simulated laser (`Lidar.scan`), the localiser (`predict`
and `correct`: ICP, in a car the in-car rule, when lost relocalisation), the door reading
(the scan to the map frame and `DoorWatcher.update`), and the whole step. Scenarios:

- ``corridor``: driving the corridor of floor 1 at 0.5 m/s (5 cm a scan), no door in view;
- ``hall``: standing at WP-E1 through door cycles of E1 (the door is read every scan);
- ``car``: inside E1 facing its door through door cycles, a person in the car;
- ``lost``: kidnapped 6 m along the corridor (every scan ICP, then relocalisation, fails).

The last line is a ``key=value`` summary.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from robot_agent.floor_maps import FloorMaps  # noqa: E402
from robot_agent.motion import BaseState, WheelOdometry  # noqa: E402
from robot_agent.scan import points_in_sensor  # noqa: E402
from robot_agent.se2 import transform_points  # noqa: E402
from robot_agent.senses import Senses  # noqa: E402
from robot_agent.survey import survey_poses  # noqa: E402
from site_model import load_site  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SITE = REPO / "examples" / "paper-building" / "site.yaml"
WARM_UP = 10
WP_E1 = np.array([16.0, 1.8, np.pi / 2])
IN_E1_FACING_DOOR = np.array([16.0, 3.75, -np.pi / 2])
PERSON_IN_E1 = np.array([[16.35, 4.1, 0.2]])


def door_fractions(scans: int, rate_hz: float = 10.0) -> np.ndarray:
    """E1's door per scan, cycling: closed 1 s, opens 2.5 s, open 4 s, closes 3 s."""
    t = np.arange(scans) / rate_hz % 10.5
    return np.interp(t, [0.0, 1.0, 3.5, 7.5, 10.5], [0.0, 0.0, 1.0, 1.0, 0.0])


def scenario(name: str, scans: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """True poses ``(scans + 1, 3)``, the pose the robot believes it starts at, E1's door
    per scan ``(scans,)`` and the people in the car."""
    if name == "corridor":
        path = survey_poses(np.array([[2.0, 1.5], [28.0, 1.5]]), 0.05)
        poses = path[np.arange(scans + 1) % path.shape[0]]
        return poses, poses[0], np.zeros(scans), None
    if name == "hall":
        poses = np.repeat(WP_E1[None], scans + 1, axis=0)
        return poses, poses[0], door_fractions(scans), None
    if name == "car":
        poses = np.repeat(IN_E1_FACING_DOOR[None], scans + 1, axis=0)
        return poses, poses[0], door_fractions(scans), PERSON_IN_E1
    start = np.array([14.0, 1.5, 0.0])  # lost: believed 6 m from where it is
    poses = start + np.outer(np.arange(scans + 1) * 0.01, [1.0, 0.0, 0.0])
    return poses, start - np.array([6.0, 0.0, 0.0]), np.zeros(scans), None


def bench_scenario(maps: FloorMaps, name: str, scans: int, seed: int) -> dict[str, float]:
    poses, believed, fractions, people = scenario(name, scans + WARM_UP)
    senses = Senses(maps, floor="1", pose=believed, seed=seed)
    # a twin in lockstep (same seed, same inputs: the same state) runs the whole step
    twin = Senses(maps, floor="1", pose=believed, seed=seed)
    odometry = WheelOdometry(np.zeros(3), np.random.default_rng(seed + 1))
    parts: dict[str, list[float]] = {"lidar": [], "localise": [], "door": [], "step": []}
    fixes: Counter[str] = Counter()
    doors = 0
    scene = maps.scene("1")
    for k in range(poses.shape[0] - 1):
        delta = odometry.update(BaseState(*poses[k]), BaseState(*poses[k + 1]))
        doors_now = {"E1": float(fractions[k]), "E2": 0.0}
        t0 = time.perf_counter()
        ranges = senses.lidar.scan("1", poses[k + 1], doors_now, people)
        t1 = time.perf_counter()
        senses.localiser.predict(delta)
        fix = senses.localiser.correct(ranges)
        t2 = time.perf_counter()
        view = None
        if senses.localiser.ok:
            pose = senses.localiser.pose
            points = transform_points(pose, points_in_sensor(ranges, senses.lidar.spec))
            view = senses._door(scene, pose, points)
        t3 = time.perf_counter()
        percept = twin.step(
            true_pose=poses[k + 1],
            floor="1",
            odometry=delta,
            door_fractions=doors_now,
            people=people,
        )
        t4 = time.perf_counter()
        assert np.array_equal(percept.pose_estimate, senses.localiser.pose)  # in lockstep
        if k < WARM_UP:
            continue
        parts["lidar"].append(t1 - t0)
        parts["localise"].append(t2 - t1)
        parts["door"].append(t3 - t2)
        parts["step"].append(t4 - t3)
        fixes[fix.value] += 1
        doors += view is not None
    row = {f"{part}_ms": 1000 * float(np.median(v)) for part, v in parts.items()}
    row |= {f"{part}_p95_ms": 1000 * float(np.percentile(v, 95)) for part, v in parts.items()}
    row["door_read"] = doors / scans
    row["fixes"] = fixes  # type: ignore[assignment]
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=300, help="timed scans per scenario")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--speedup", type=float, nargs="+", default=[1.0, 5.0, 10.0])
    args = parser.parse_args()
    site = load_site(SITE)
    summary: dict[str, str] = {"threads": "1"}
    with tempfile.TemporaryDirectory() as cache:
        maps = FloorMaps(site, seed=args.seed, cache_dir=cache)
        print("| maps | floors | points | from | map s | grid s |\n|---|---|---|---|---|---|")
        for label, m in (("first process", maps), ("second process", None)):
            m = m or FloorMaps(site, seed=args.seed, cache_dir=cache)
            for b in m.prepare():
                print(
                    f"| {b.geometry.name} ({label}) | {', '.join(b.floors)} | {b.points} | "
                    f"{b.origin} | {b.map_s:.2f} | {b.grid_s:.2f} |"
                )
            total = sum(b.map_s + b.grid_s for b in m.builds)
            summary[f"maps_{m.builds[0].origin}_s"] = f"{total:.1f}"
        print(
            "\n| scenario | lidar ms | localise ms | door ms | step ms (p95) | robots/core "
            + " | ".join(f"x{s:g}" for s in args.speedup)
            + " | fixes | door read |\n|---|---|---|---|---|"
            + "---|" * len(args.speedup)
            + "---|---|"
        )
        for name in ("corridor", "hall", "car", "lost"):
            row = bench_scenario(maps, name, args.scans, args.seed)
            per_core = [1000.0 / (10.0 * s * row["step_ms"]) for s in args.speedup]
            print(
                f"| {name} | {row['lidar_ms']:.2f} | {row['localise_ms']:.2f} | "
                f"{row['door_ms']:.3f} | {row['step_ms']:.2f} ({row['step_p95_ms']:.2f}) | "
                + " | ".join(f"{n:.0f}" for n in per_core)
                + f" | {dict(row['fixes'])} | {row['door_read']:.0%} |"  # type: ignore[call-overload]
            )
            for part in ("lidar", "localise", "door", "step"):
                summary[f"{name}_{part}_ms"] = f"{row[f'{part}_ms']:.3f}"
    print("\nrobots/core: 1000 / (10 Hz x speed-up x step ms), one core, one robot's step each")
    print("\n" + " ".join(f"{k}={v}" for k, v in summary.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
