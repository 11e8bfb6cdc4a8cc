from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from broker.core.config import DispatchConfig
from broker.core.dispatcher import Dispatcher
from broker.core.inputs import DoorState, Health
from site_model import Site, load_site

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="session")
def paper_site() -> Site:
    return load_site(ROOT / "examples/paper-building/site.yaml")


def make_site(*, cars: int = 2, robots: int = 2, area: float = 2.0, floors: int = 6) -> Site:
    """A tower with `cars` identical commandable cars serving every floor."""
    floor_names = [str(i) for i in range(floors)]
    hall = {"WP-E": {"x": 0.0, "y": 0.0, "theta": 1.57}, "WP-EI": {"x": 0.0, "y": 2.0}}
    return Site.model_validate(
        {
            "name": "tower",
            "floors": [
                {"name": n, "elevation": 3.5 * i, "waypoints": hall}
                for i, n in enumerate(floor_names)
            ],
            "elevators": [
                {
                    "id": f"C{c}",
                    "floors": floor_names,
                    "capacity": {"robots": robots, "area_m2": area},
                    "adapter": {"type": "tcp", "host": "127.0.0.1", "port": 7200 + c},
                    "outside_waypoint": "WP-E",
                    "inside_waypoint": "WP-EI",
                }
                for c in range(cars)
            ],
        }
    )


def make_dispatcher(site: Site, **config) -> Dispatcher:
    ids = (f"ride-{i}" for i in itertools.count(1))
    dispatcher = Dispatcher(site, DispatchConfig(**config), new_id=lambda: next(ids))
    for car in site.elevators:
        if car.adapter.type != "none":
            dispatcher.adapter_state(
                elevator_id=car.id,
                health=Health.connected,
                floor=None,
                door=DoorState.unknown,
                now=0.0,
            )
    return dispatcher
