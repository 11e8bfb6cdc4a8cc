"""Navigation benchmark: the planner's time, the follower's accuracy, the altimeter's error.

    .venv/bin/python bench/nav.py [--plans 200] [--drives 200] [--rides 1000] [--seed 0]

- planner: `plan_path` on the paper building's floors (30 x 14 m at 0.05 m: 186,000 cells)
  between random free cells joined to a waypoint, and to the waypoint itself; the first call
  in the process (numba's compile or cache load) apart;
- follower: `PathFollower` on the simulated base (`BaseState.step`, 20 Hz) from random free
  starts and headings to the floor's waypoints, the pose estimate the truth plus ICP-sized
  noise (5 mm, 3 mrad): the final position and heading errors, the time per metre of path,
  and how often the robot's centre entered an inflated cell;
- altimeter: `simulate_ride` (BMP390 + BMI088 figures, `VerticalFilter`) over seeded car trips
  of one floor up and down (3.5 m), none (a stop on the same floor) and two floors up: the
  displacement error when the door opens, and the worst from the door's close on.

Tables in Markdown; the last line a ``key=value`` summary.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

from robot_agent.altimeter import simulate_ride
from robot_agent.grid import OccupancyGrid, floor_grid
from robot_agent.motion import BaseState, PathFollower
from robot_agent.planner import Path as PlannedPath
from robot_agent.planner import plan_path
from robot_agent.se2 import wrap_angle
from robot_agent.survey import floor_scene
from site_model import load_site

SITE = Path(__file__).resolve().parents[1] / "examples" / "paper-building" / "site.yaml"
DT = 0.05
ESTIMATE_SIGMA = np.array([0.005, 0.005, 0.003])


def _tasks(grid: OccupancyGrid, goals: list[np.ndarray], n: int, rng: np.random.Generator):
    labels, _ = ndimage.label(~grid.blocked)
    for _ in range(n):
        goal = goals[rng.integers(len(goals))]
        ij, _ = grid.cells(goal[None, :2])
        free = np.argwhere(labels == labels[ij[0, 0], ij[0, 1]])
        start = grid.centres(free[rng.integers(free.shape[0])][None])[0]
        yield start, goal


def _pct(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q))


def bench_planner(floors, n: int, rng: np.random.Generator) -> dict[str, float]:
    grid, goals = floors["1"]
    t0 = time.perf_counter()
    plan_path(grid, np.array([4.0, -2.5]), np.array([26.0, 5.5, 0.0]))
    first_ms = (time.perf_counter() - t0) * 1e3
    times, lengths = [], []
    for name, (grid, goals) in floors.items():
        for start, goal in _tasks(grid, goals, n, rng):
            t0 = time.perf_counter()
            path = plan_path(grid, start, goal)
            times.append((time.perf_counter() - t0) * 1e3)
            lengths.append(path.length_m)
        del name
    ms = np.array(times)
    print(f"\n## Planner ({len(ms)} plans on floors {', '.join(floors)}, grid {grid.shape})\n")
    print("| first call ms | median ms | p95 ms | max ms | median path m |")
    print("|---|---|---|---|---|")
    print(
        f"| {first_ms:.0f} | {np.median(ms):.1f} | {_pct(ms, 95):.1f} | {ms.max():.1f} "
        f"| {np.median(lengths):.1f} |"
    )
    return {"plan_median_ms": round(float(np.median(ms)), 2), "plan_p95_ms": round(_pct(ms, 95), 2)}


def _drive(grid: OccupancyGrid, path: PlannedPath, state: BaseState, rng: np.random.Generator):
    follower, t, blocked = PathFollower(path), 0.0, 0
    while t < 400.0:
        command = follower.command(state.pose + rng.normal(0.0, ESTIMATE_SIGMA))
        if command.arrived:
            return state, t, blocked
        state = state.step(command.v, command.w, DT)
        blocked += bool(grid.is_blocked(state.pose[None, :2])[0])
        t += DT
    return state, math.inf, blocked


def bench_follower(floors, n: int, rng: np.random.Generator) -> dict[str, float]:
    position, heading, per_metre, entered, failed = [], [], [], 0, 0
    for grid, goals in floors.values():
        for start, goal in _tasks(grid, goals, n, rng):
            path = plan_path(grid, start, goal)
            state = BaseState(*start, rng.uniform(-math.pi, math.pi))
            end, seconds, blocked = _drive(grid, path, state, rng)
            if not math.isfinite(seconds):
                failed += 1
                continue
            position.append(float(np.hypot(*(end.pose[:2] - goal[:2]))) * 1e3)
            heading.append(abs(float(wrap_angle(end.theta - goal[2]))) * 1e3)
            if path.length_m > 1.0:
                per_metre.append(seconds / path.length_m)
            entered += blocked > 0
    pos, hdg = np.array(position), np.array(heading)
    print(f"\n## Follower ({len(pos)} drives arrived, {failed} did not)\n")
    print(
        "| position mm: median | p95 | max | heading mrad: median | p95 | max "
        "| s per m of path | drives entering inflated cells |"
    )
    print("|---|---|---|---|---|---|---|---|")
    print(
        f"| {np.median(pos):.1f} | {_pct(pos, 95):.1f} | {pos.max():.1f} | {np.median(hdg):.1f} "
        f"| {_pct(hdg, 95):.1f} | {hdg.max():.1f} | {np.median(per_metre):.2f} | {entered} |"
    )
    return {"follow_pos_p95_mm": round(_pct(pos, 95), 1), "follow_entered": entered}


def bench_altimeter(n: int, seed: int) -> dict[str, float]:
    print(f"\n## Altimeter ({n} seeded rides per distance)\n")
    print("| trip m | at door open: median cm | p95 | p99 | max | worst in the ride: p99 | max |")
    print("|---|---|---|---|---|---|---|")
    summary: dict[str, float] = {}
    for distance in (3.5, 0.0, -3.5, 7.0):
        rides = [simulate_ride(np.random.default_rng(seed + k), distance) for k in range(n)]
        final = np.abs([r.at_door_open_m for r in rides]) * 100
        worst = np.array([r.worst_m for r in rides]) * 100
        print(
            f"| {distance:+.1f} | {np.median(final):.1f} | {_pct(final, 95):.1f} "
            f"| {_pct(final, 99):.1f} | {final.max():.1f} | {_pct(worst, 99):.1f} "
            f"| {worst.max():.1f} |"
        )
        summary[f"alt_{distance:+.1f}_max_cm"] = round(float(final.max()), 1)
    return summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plans", type=int, default=200, help="plans per floor")
    parser.add_argument("--drives", type=int, default=100, help="drives per floor")
    parser.add_argument("--rides", type=int, default=1000, help="rides per trip distance")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    site = load_site(SITE)
    floors = {}
    for name in ("1", "0"):
        goals = [np.array([w.x, w.y, w.theta]) for w in site.floor(name).waypoints.values()]
        floors[name] = (floor_grid(floor_scene(site, name)), goals)
    rng = np.random.default_rng(args.seed)
    summary = bench_planner(floors, args.plans, rng)
    summary |= bench_follower(floors, args.drives, rng)
    summary |= bench_altimeter(args.rides, args.seed)
    print("\n" + " ".join(f"{k}={v}" for k, v in summary.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
