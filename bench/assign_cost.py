"""Micro-benchmark: the dispatcher's cost of one at-hall ride request as rides pile up (no HTTP).

The example building (one commandable car, E1: one robot at a time), pure `Dispatcher` calls on
a fake clock. For each W in `--waiting` the fleet is set up, then `--probes` inputs are timed
one by one: an at-hall `request` of a new robot, then a `tick` (what the clock sends every
0.2 s). Scenarios:

- `queued`: W rides wait at the hall that no car can take (robots larger than the car), the
  probe's robot fits: each input used to try every waiting ride on the car again;
- `planned`: W at-hall rides already in E1's plan (what `bench/api_load.py`'s `assign@W` does
  with the default config: the shared policy can always append a ride at the plan's end, so
  nobody stays queued and the plan grows to 2W stops). The plan is built directly (one ride
  after another, none delayed by another yet), not by W insertions.

- `fleet`: C cars (C = 10, 100) of the load benchmark's tower (`bench/broker_load.py`, 10
  floors), every car told where it is; 300 at-hall rides between random floors (seeded), one
  every 0.5 s with a tick between: the cost of one request when every car may take it (the
  first 100 warm the plans up, the rest are timed).

Insertion searches are counted by wrapping `assignment.insert_ride`.

    python bench/assign_cost.py [--waiting 10,100,1000] [--planned 10,30,100] [--probes 5]
        [--fleet 10,100]

Prints a table and, last, a line of key=value pairs.
"""

from __future__ import annotations

import argparse
import itertools
import random
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: python bench/assign_cost.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from broker.core import assignment, planner
from broker.core.config import DispatchConfig
from broker.core.dispatcher import Dispatcher
from broker.core.inputs import DoorState, Health
from broker.core.planner import Stop
from broker.core.ride import RideState
from site_model import Site, load_site

SITE = Path(__file__).resolve().parents[1] / "examples/paper-building/site.yaml"
SEARCHES = [0]


def _counted(*args: Any, **kwargs: Any) -> planner.Insertion | None:
    SEARCHES[0] += 1
    return planner.insert_ride(*args, **kwargs)


def dispatcher() -> Dispatcher:
    ids = (f"ride-{i}" for i in itertools.count(1))
    d = Dispatcher(load_site(SITE), DispatchConfig(), new_id=lambda: next(ids))
    d.adapter_state(
        elevator_id="E1", health=Health.connected, floor=None, door=DoorState.unknown, now=0.0
    )
    return d


def ask(d: Dispatcher, robot: str, now: float, *, footprint: float = 0.3) -> None:
    d.request(
        robot_id=robot, client_request_id="c", origin="0", destination="2",
        footprint_m2=footprint, priority=0, at_hall=True, now=now,
    )  # fmt: skip


def setup(scenario: str, waiting: int) -> Dispatcher:
    d = dispatcher()
    if scenario == "queued":
        for i in range(waiting):
            ask(d, f"big-{i}", 1.0 + i * 1e-3, footprint=2.5)  # larger than E1 (1.9 m2)
        return d
    car = d.cars["E1"]
    ask(d, "first", 1.0)  # E1 is called: travelling, its first stop locked
    first = next(iter(d.rides.values()))
    for i in range(waiting - 1):
        ride = f"planned-{i}"
        d.rides[ride] = replace(first, id=ride, robot_id=ride, state=RideState.assigned)
        car.plan = [*car.plan, Stop("0", (ride,)), Stop("2", (), (ride,))]
    return d


def measure(scenario: str, waiting: int, probes: int) -> dict[str, float]:
    d = setup(scenario, waiting)
    request_s, tick_s, request_n, tick_n = [], [], [], []
    now = 2.0
    for i in range(probes):
        now += 0.2
        SEARCHES[0] = 0
        start = time.perf_counter()
        ask(d, f"probe-{i}", now)
        request_s.append(time.perf_counter() - start)
        request_n.append(SEARCHES[0])
        now += 0.2
        SEARCHES[0] = 0
        start = time.perf_counter()
        d.tick(now=now)
        tick_s.append(time.perf_counter() - start)
        tick_n.append(SEARCHES[0])
    return {
        "request_ms": statistics.median(request_s) * 1000,
        "request_searches": statistics.median(request_n),
        "tick_ms": statistics.median(tick_s) * 1000,
        "tick_searches": statistics.median(tick_n),
    }


def fleet(cars: int) -> dict[str, float]:
    from bench.broker_load import tower

    site = Site.model_validate(tower(cars, 10))
    ids = (f"ride-{i}" for i in itertools.count(1))
    d = Dispatcher(site, DispatchConfig(), new_id=lambda: next(ids))
    for car in site.elevators:
        d.adapter_state(
            elevator_id=car.id, health=Health.connected, floor="0", door=DoorState.closed,
            now=0.0,
        )  # fmt: skip
    rng, floors = random.Random(1), [str(f) for f in range(10)]
    request_s, request_n = [], []
    for i in range(300):
        now = 1.0 + 0.5 * i
        origin, destination = rng.sample(floors, 2)
        SEARCHES[0] = 0
        start = time.perf_counter()
        d.request(
            robot_id=f"r{i}", client_request_id="c", origin=origin, destination=destination,
            footprint_m2=0.3, priority=0, at_hall=True, now=now,
        )  # fmt: skip
        if i >= 100:
            request_s.append(time.perf_counter() - start)
            request_n.append(SEARCHES[0])
        d.tick(now=now + 0.25)
    return {
        "request_ms": statistics.median(request_s) * 1000,
        "request_searches": statistics.median(request_n),
        "tick_ms": float("nan"),
        "tick_searches": 0.0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--waiting", default="10,100,1000")
    parser.add_argument("--planned", default="10,30,100")
    parser.add_argument("--probes", type=int, default=5)
    parser.add_argument("--fleet", default="10,100")
    args = parser.parse_args()
    assignment.insert_ride = _counted  # type: ignore[assignment]  (this process only)
    rows: dict[tuple[str, int], dict[str, float]] = {}
    for scenario, levels in (("queued", args.waiting), ("planned", args.planned)):
        for w in (int(x) for x in levels.split(",") if x):
            rows[scenario, w] = measure(scenario, w, args.probes)
    for c in (int(x) for x in args.fleet.split(",") if x):
        rows["fleet", c] = fleet(c)
    print(
        "| scenario | W (C: cars) | request p50 ms | searches/request | tick p50 ms "
        "| searches/tick |"
    )
    print("|---|---|---|---|---|---|")
    for (scenario, w), r in rows.items():
        print(
            f"| {scenario} | {w} | {r['request_ms']:.2f} | {r['request_searches']:.0f} "
            f"| {r['tick_ms']:.2f} | {r['tick_searches']:.0f} |"
        )
    pairs = []
    for scenario in ("queued", "planned", "fleet"):
        ws = sorted(w for s, w in rows if s == scenario)
        for w in ws:
            r = rows[scenario, w]
            pairs += [
                f"{scenario}{w}_request_ms={r['request_ms']:.2f}",
                f"{scenario}{w}_searches={r['request_searches'] + r['tick_searches']:.0f}",
            ]
        if len(ws) >= 2:
            lo, hi = rows[scenario, ws[0]], rows[scenario, ws[-1]]
            ratio = hi["request_ms"] / max(lo["request_ms"], 1e-9)
            pairs.append(f"{scenario}_ratio_{ws[-1]}_vs_{ws[0]}={ratio:.1f}")
    print(" ".join(pairs))


if __name__ == "__main__":
    main()
