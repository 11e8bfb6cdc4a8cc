"""Benchmark: sharing a group of cars between robots and people, against the baselines.

Runs `bench.fleet` (simulated time, no I/O: the emulator's car model with its seeded
people, the broker's dispatcher, robots acting on their instructions). The ways of taking
the cars, on the same building, people and robot missions, every brokered one with the same
evidence (the robots' barometer, `--barometer-sigma`, 0.3 m: a fused BMP390-class barometer
and IMU):

- `shared`: this broker (group assignment, shared rides, verified arrival);
- `fcfs_exclusive`: the same broker with Open-RMF's lift policy: one ride at a time per car,
  first come first served;
- `oracle`: `shared` told each car's true floor at every stop (an elevator with floor
  feedback): nothing left to verify, the lower bound that shows what verification costs;
- `shared no baro`: `shared` without the barometer (only the kinematic model and sightings);
- `paper`: the paper's procedure with no broker: each robot presses the buttons itself and takes
  the first door opening after the door closed as its arrival (Palacín et al. 2023, Tables 2-3;
  robots wait for a car no other robot uses).

    python bench/dispatch.py [--robots 6] [--rides 48] [--people-rate 2] [--seeds 3]
        [--barometer-sigma 0.3] [--speed-factors 0.5,2.0]

Prints a table (wrong floor: robots that left on another floor than their destination; not
done: mission legs never ridden; stuck: rides still in a car when the run ended; stayed in:
stops a robot was told to stay in the car at; at own floor: those of them at its own
destination, not yet verified, the price of verification; wait: from the request to driving
into the car; trip: from the request to leaving the car), then the speed-mismatch scenario
(`shared` with cars that run each of `--speed-factors` times the speed and acceleration the
site file tells the broker), the ratios and, last, a line of key=value pairs.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: python bench/dispatch.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.fleet import Result, simulate, tower
from site_model import Site


def p95(values: list[float]) -> float:
    return statistics.quantiles(values, n=20)[-1] if len(values) >= 2 else (values or [0.0])[0]


def run(
    args: argparse.Namespace,
    site: Site,
    name: str,
    policy: str,
    *,
    barometer: float | None = None,
    speed_factor: float = 1.0,
) -> Result:
    """One variant over every seed, summed."""
    total = Result(name, -1)
    for seed in range(args.seeds):
        total.add(
            simulate(
                site, policy, robots=args.robots, rides=args.rides, people=args.people_rate,
                seed=seed, barometer=barometer, speed_factor=speed_factor,
            )
        )  # fmt: skip
    return total


def mean(values: list[float]) -> float:
    return statistics.fmean(values) if values else 0.0


def table(columns: list[tuple[str, int]], totals: dict[str, Result]) -> None:
    header = "".join(
        f"{name:<{w}}" if i == 0 else f"{name:>{w}}" for i, (name, w) in enumerate(columns)
    )
    print(header)
    print("-" * len(header))
    for policy, r in totals.items():
        cells = [
            policy,
            len(r.journeys),
            r.wrong_floor,
            r.failed,
            r.stuck,
            r.stays,
            r.unverified_at_target,
            f"{mean(r.waits):.1f}",
            f"{p95(r.waits):.1f}",
            f"{mean(r.journeys):.1f}",
            f"{p95(r.journeys):.1f}",
            f"{3600.0 * len(r.journeys) / max(r.sim_s, 1.0):.1f}",
        ]
        print(
            "".join(
                f"{cell:<{w}}" if i == 0 else f"{cell:>{w}}"
                for i, (cell, (_, w)) in enumerate(zip(cells, columns, strict=True))
            )
        )


def main() -> None:
    started = time.perf_counter()
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cars", type=int, default=2)
    parser.add_argument("--floors", type=int, default=8)
    parser.add_argument("--robots", type=int, default=6)
    parser.add_argument("--rides", type=int, default=48, help="rides in all, per seed")
    parser.add_argument("--people-rate", type=float, default=2.0, help="people per car per minute")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument(
        "--barometer-sigma",
        type=float,
        default=0.3,
        help="noise (m) of the robots' vertical displacement over a trip, in every brokered "
        "variant but `shared no baro`",
    )
    parser.add_argument(
        "--speed-factors",
        default="0.5,2.0",
        help="comma-separated speed factors of the cars in the speed-mismatch scenario",
    )
    args = parser.parse_args()
    if args.barometer_sigma <= 0:
        parser.error(f"--barometer-sigma must be > 0 (metres), got {args.barometer_sigma}")
    site = tower(args.cars, args.floors)
    baro = args.barometer_sigma
    variants = {
        "shared": ("shared", baro),
        "fcfs_exclusive": ("fcfs_exclusive", baro),
        "oracle": ("oracle", baro),
        "shared no baro": ("shared", None),
        "paper": ("paper", None),
    }
    totals = {
        name: run(args, site, name, policy, barometer=barometer)
        for name, (policy, barometer) in variants.items()
    }
    mismatch = {
        f"shared @{f}x": run(args, site, f"shared @{f}x", "shared", barometer=baro, speed_factor=f)
        for f in (float(x) for x in args.speed_factors.split(",") if x)
    }
    print(
        f"{args.cars} cars, {args.floors} floors, {args.robots} robots, {args.rides} rides x "
        f"{args.seeds} seeds, people {args.people_rate}/min per car, barometer sigma "
        f"{baro} m, simulated time\n"
    )
    columns = [
        ("policy", 16), ("rides", 7), ("wrong floor", 13), ("not done", 10), ("stuck", 7),
        ("stayed in", 11), ("at own floor", 14), ("wait mean s", 13), ("wait p95 s", 12),
        ("trip mean s", 13), ("trip p95 s", 12), ("rides/h", 9),
    ]  # fmt: skip
    table(columns, totals)
    if mismatch:
        print("\ncars faster or slower than the site file says (the broker is not told):\n")
        table(columns, mismatch)
    ours, base, oracle, paper = (totals[k] for k in ("shared", "fcfs_exclusive", "oracle", "paper"))
    wait = {name: mean(r.waits) for name, r in totals.items()}
    trip = {name: mean(r.journeys) for name, r in totals.items()}
    wait_reduction = 1.0 - wait["shared"] / wait["fcfs_exclusive"]
    trip_ratio = trip["shared"] / trip["oracle"]
    brokered = [ours, base, oracle, *mismatch.values()]
    print(
        f"\nshared against fcfs_exclusive: mean wait {1.0 - wait_reduction:.2f}x "
        f"(reduction {wait_reduction:.2f}), mean trip "
        f"{trip['shared'] / trip['fcfs_exclusive']:.2f}x"
        f"; against oracle: mean trip {trip_ratio:.2f}x, mean wait "
        f"{wait['shared'] / wait['oracle']:.2f}x; wrong floors: brokered "
        f"{sum(r.wrong_floor for r in brokered)}/{sum(len(r.journeys) for r in brokered)}, "
        f"paper {paper.wrong_floor}/{len(paper.journeys)}"
    )
    summary = {
        "rides": args.rides * args.seeds,
        "shared_wait_mean_s": f"{wait['shared']:.1f}",
        "fcfs_wait_mean_s": f"{wait['fcfs_exclusive']:.1f}",
        "oracle_wait_mean_s": f"{wait['oracle']:.1f}",
        "shared_trip_mean_s": f"{trip['shared']:.1f}",
        "fcfs_trip_mean_s": f"{trip['fcfs_exclusive']:.1f}",
        "oracle_trip_mean_s": f"{trip['oracle']:.1f}",
        "shared_no_baro_trip_mean_s": f"{trip['shared no baro']:.1f}",
        "paper_trip_mean_s": f"{trip['paper']:.1f}",
        "paper_wrong_floor": paper.wrong_floor,
        "mismatch_not_done": sum(r.failed for r in mismatch.values()),
        "wait_reduction_vs_fcfs": f"{wait_reduction:.3f}",
        "trip_ratio_vs_oracle": f"{trip_ratio:.3f}",
        "wrong_floor": sum(r.wrong_floor for r in brokered),
        "stuck": sum(r.stuck for r in brokered),
        "run_s": f"{time.perf_counter() - started:.0f}",
    }
    print(" ".join(f"{k}={v}" for k, v in summary.items()))


if __name__ == "__main__":
    main()
