"""Benchmark: the rides after a broker restart, with and without the cars' restored models.

Runs `bench.fleet` (simulated time, the emulator's car model, the broker's dispatcher, robots
on their instructions). A first broker serves `--before` rides and learns its cars; then it is
"restarted": a new dispatcher, on the same cars (they stay where they are, `--down-s` seconds
later), serves the next `--after` rides, once starting from nothing (what issue 8 measured)
and once with what the first one learnt (`broker.core.learnt`: the timing of each car and its
last verified floor, through JSON as the database keeps them).

    python bench/restart.py [--seeds 5] [--before 20] [--after 10] [--robots 2]
        [--people-rate 0.4] [--speed-factors 0.6,1.0,1.6]

Prints, per speed factor of the cars (how much faster they run than the site file says),
the stays in the car (`stay_in_car`: the probes) and wrong floors in the rides after the
restart, summed over the seeds, then one line of key=value pairs.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: python bench/restart.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.fleet.brokered import BrokeredFleet
from bench.fleet.model import Result, emulated_cars, missions
from broker.core.learnt import StoredModel, learnt
from site_model import Site, load_site

SITE = Path(__file__).resolve().parents[1] / "examples/paper-building/site.yaml"


def after_restart(
    site: Site, args: argparse.Namespace, *, seed: int, speed_factor: float, restore: bool
) -> Result:
    sims = emulated_cars(
        site, people=args.people_rate, seed=seed, speed_factor=speed_factor,
        accel_factor=speed_factor,
    )  # fmt: skip
    first = BrokeredFleet(
        site, sims, missions(site, args.robots, args.before, seed), Result("before", seed),
        policy="shared", barometer=None,
    )  # fmt: skip
    first.run()
    stored = {}
    for car_id, car in first.d.cars.items():
        floor, at = car.estimator.last_verified or (None, None)
        # the restarted broker's clock starts at 0, `down_s` after the first one stopped
        verified_at = None if at is None else at - first.t - args.down_s
        stored[car_id] = StoredModel(
            json.loads(json.dumps(learnt(car.estimator))), floor, verified_at
        )
    for sim in sims.values():  # the cars go on while the broker is down
        sim.advance(args.down_s)
    # the robots start where the first run left them
    fleet = missions(site, args.robots, args.after, seed + 1000)
    for robot, old in zip(fleet, first.riders, strict=True):
        robot.floor = old.robot.floor
        if robot.legs and robot.legs[0] == robot.floor:
            robot.legs = robot.legs[1:]
    second = BrokeredFleet(
        site, sims, fleet, Result("after", seed), policy="shared", barometer=None
    )
    if restore:
        ignored = second.d.restore_models(stored, now=0.0)
        assert not ignored, ignored
    second.run()
    return second.result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--before", type=int, default=20)
    parser.add_argument("--after", type=int, default=10)
    parser.add_argument("--robots", type=int, default=2)
    parser.add_argument("--people-rate", type=float, default=0.4)
    parser.add_argument("--down-s", type=float, default=30.0)
    parser.add_argument("--speed-factors", default="0.6,1.0,1.6")
    args = parser.parse_args()
    site = load_site(SITE)
    factors = [float(f) for f in args.speed_factors.split(",")]
    print(
        f"paper building, {args.robots} robots, {args.people_rate} people/min, "
        f"{args.before} rides learnt, then {args.after} rides after a restart, "
        f"{args.seeds} seeds"
    )
    print(f"{'cars x':>7} {'models':>9} {'rides':>6} {'stays':>6} {'/ride':>6} "
          f"{'wrong':>6} {'mean trip s':>12}")  # fmt: skip
    summary = []
    for factor in factors:
        for restore in (False, True):
            total = Result("after", -1)
            for seed in range(args.seeds):
                total.add(
                    after_restart(site, args, seed=seed, speed_factor=factor, restore=restore)
                )
            name = "restored" if restore else "none"
            per_ride = total.stays / max(1, total.done)
            trip = statistics.mean(total.journeys) if total.journeys else float("nan")
            print(
                f"{factor:>7.2f} {name:>9} {total.done:>6} {total.stays:>6} {per_ride:>6.2f} "
                f"{total.wrong_floor:>6} {trip:>12.1f}"
            )
            summary.append(f"stays_{factor}_{name}={total.stays}")
            summary.append(f"wrong_{factor}_{name}={total.wrong_floor}")
    print(" ".join(summary))


if __name__ == "__main__":
    main()
