"""Shared fixtures: the paper building, an in-process emulator on free ports, fast options.

(The check that no test leaves a task running is the suite's, in ``tests/conftest.py``.)
"""

from __future__ import annotations

import json
import socket
from collections.abc import AsyncIterator, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from elevator_adapters.base import AdapterOptions
from elevator_adapters.emulator.device import DeviceOptions
from elevator_adapters.emulator.runner import Emulator
from site_model import Site, load_site
from tests.elevator_adapters.raw_client import RawClient

SITE_FILE = Path(__file__).parents[2] / "examples" / "paper-building" / "site.yaml"

# short timeouts so that every failure case is detected in well under a second
FAST = AdapterOptions(
    connect_timeout_s=0.5,
    command_timeout_s=0.3,
    keepalive_s=0.2,
    unavailable_after_s=0.6,
    backoff_initial_s=0.02,
    backoff_max_s=0.1,
)


@pytest.fixture(autouse=True)
async def close_raw_clients() -> AsyncIterator[None]:
    yield
    while RawClient.opened:
        await RawClient.opened.pop().close()


@pytest.fixture
def site() -> Site:
    return load_site(SITE_FILE)


def with_elevator(site: Site, **changes: Any) -> Site:
    """The site with E1 changed (e.g. ``feedback=True`` or another ``adapter``)."""
    e1 = site.elevator("E1").model_copy(update=changes)
    return site.model_copy(update={"elevators": [e1, *site.elevators[1:]]})


@pytest.fixture
def device_options() -> DeviceOptions:
    return DeviceOptions(max_hold_s=2.0, idle_timeout_s=2.0)


@pytest.fixture
async def emulator(site: Site, device_options: DeviceOptions) -> AsyncIterator[Emulator]:
    async with Emulator(
        site, bind_port_override=0, speedup=20.0, device_options=device_options, seed=1
    ) as emu:
        yield emu


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _zenoh_config(**fields: Any) -> zenoh.Config:
    base = {"mode": "peer", "scouting": {"multicast": {"enabled": False}}}
    return zenoh.Config.from_json5(json.dumps({**base, **fields}))


@pytest.fixture
def zenoh_pair() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """Two zenoh sessions joined over loopback only: (publisher side, subscriber side)."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    first = zenoh.open(_zenoh_config(listen={"endpoints": [endpoint]}))
    second = zenoh.open(_zenoh_config(connect={"endpoints": [endpoint]}, listen={"endpoints": []}))
    try:
        yield first, second
    finally:
        second.close()
        first.close()
