"""`simulate`: one run of a policy on a building, its people and its robots' missions."""

from __future__ import annotations

from bench.fleet.brokered import BrokeredFleet
from bench.fleet.model import Result, emulated_cars, missions
from bench.fleet.paper import PaperFleet
from site_model import Site


def simulate(
    site: Site,
    policy: str,
    *,
    robots: int,
    rides: int,
    people: float,
    seed: int,
    barometer: float | None = None,
    speed_factor: float = 1.0,
    accel_factor: float | None = None,
) -> Result:
    """Run the robots' missions to the end (or 4 simulated hours) under `policy`: ``shared``,
    ``fcfs_exclusive``, ``oracle`` (``shared`` told each car's true floor at every stop) or
    ``paper``."""
    sims = emulated_cars(
        site,
        people=people,
        seed=seed,
        speed_factor=speed_factor,
        accel_factor=speed_factor if accel_factor is None else accel_factor,
    )
    fleet = missions(site, robots, rides, seed)
    result = Result(policy, seed)
    if policy == "paper":
        PaperFleet(sims, fleet, result).run()
    else:
        oracle = policy == "oracle"
        BrokeredFleet(
            site, sims, fleet, result, policy="shared" if oracle else policy, barometer=barometer,
            oracle=oracle,
        ).run()  # fmt: skip
    return result
