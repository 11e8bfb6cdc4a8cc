"""A whole ride through the TCP adapter, checked against the emulator's ground truth on zenoh.

The steps are the paper's (Tables 2-3): call the car to the robot's floor, hold the door when
it opens, send it to the destination, release the door; at the destination hold it again
while the robot leaves, then release it. Ground truth comes over a second zenoh session joined
on loopback, as the robot simulator would receive it.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator, Callable
from typing import Any

import pytest
import zenoh

from elevator_adapters.base import AdapterHealth, DeviceState
from elevator_adapters.emulator.runner import Emulator
from elevator_adapters.tcp import TcpAdapter
from site_model import Site, TcpAdapterSpec
from site_model.keys import truth_key
from tests.elevator_adapters.conftest import FAST, free_port, with_elevator

Truth = dict[str, Any]
KEYS = {"t", "floor", "position_m", "door_fraction", "moving", "direction", "load"}


class TruthFeed:
    """Ground-truth samples from zenoh, handed from zenoh's thread to the event loop."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        loop = asyncio.get_running_loop()
        self.queue: asyncio.Queue[Truth] = asyncio.Queue()
        self.seen: list[Truth] = []

        def on_sample(sample: zenoh.Sample) -> None:
            truth = json.loads(sample.payload.to_bytes())
            loop.call_soon_threadsafe(self.queue.put_nowait, truth)

        self._subscriber = session.declare_subscriber(key, on_sample)

    async def until(self, predicate: Callable[[Truth], bool], bound_s: float = 10.0) -> Truth:
        async with asyncio.timeout(bound_s):
            while True:
                truth = await self.queue.get()
                self.seen.append(truth)
                if predicate(truth):
                    return truth

    async def during(self, seconds: float) -> list[Truth]:
        samples: list[Truth] = []
        loop = asyncio.get_running_loop()
        end = loop.time() + seconds
        while (left := end - loop.time()) > 0:
            try:
                samples.append(await asyncio.wait_for(self.queue.get(), left))
            except TimeoutError:
                break
        self.seen += samples
        return samples

    def close(self) -> None:
        self._subscriber.undeclare()


@pytest.fixture
async def ride(
    site: Site, zenoh_pair: tuple[zenoh.Session, zenoh.Session], request: pytest.FixtureRequest
) -> AsyncIterator[tuple[Emulator, TcpAdapter, TruthFeed]]:
    feedback, people_rate, seed, speedup = getattr(request, "param", (False, 0.0, 0, 20.0))
    spec = TcpAdapterSpec(type="tcp", host="127.0.0.1", port=free_port())
    site = with_elevator(site, adapter=spec, feedback=feedback)
    publisher_side, subscriber_side = zenoh_pair
    feed = TruthFeed(subscriber_side, truth_key(site.name, "E1"))
    emulator = Emulator(
        site, speedup=speedup, zenoh_session=publisher_side, people_rate=people_rate, seed=seed
    )
    floors = tuple(site.elevator("E1").floors)
    adapter = TcpAdapter("E1", spec.host, spec.port, floors, feedback=feedback, options=FAST)
    try:
        async with emulator, adapter:
            await feed.until(lambda t: True)  # the subscription is live
            yield emulator, adapter, feed
    finally:
        feed.close()


def level_open(floor: str) -> Callable[[Truth], bool]:
    return lambda t: t["floor"] == floor and t["door_fraction"] == 1.0


async def test_ride_from_floor_2_to_floor_minus_1_step_by_step(
    ride: tuple[Emulator, TcpAdapter, TruthFeed],
) -> None:
    emulator, adapter, feed = ride
    first = await feed.until(lambda t: True)
    assert set(first) == KEYS and first["floor"] == "0" and first["door_fraction"] == 0.0

    # 2: send_elevator(E1, Floor2): the robot waits at floor 2
    await adapter.press_floor("2")
    travelling = await feed.until(lambda t: t["moving"])
    assert travelling["direction"] == "up" and travelling["door_fraction"] == 0.0
    # 3-4: the door starts opening at floor 2: KeepOpen
    opening = await feed.until(lambda t: t["floor"] == "2" and t["door_fraction"] > 0)
    assert opening["position_m"] == 7.0 and not opening["moving"]
    await adapter.hold_door()
    assert adapter.state.door_held
    # 5-6: fully open, and it stays open well past its dwell time while the robot drives in
    await feed.until(level_open("2"))
    held = await feed.during(0.6)  # 12 s of simulated time, dwell is 4 s
    assert held and all(level_open("2")(t) for t in held)
    assert held[-1]["t"] - held[0]["t"] > emulator.site.elevator("E1").timing.door_dwell_s

    # 7-8: destination -1, then Close
    await adapter.press_floor("-1")
    await adapter.release_door()
    closing = await feed.until(lambda t: t["door_fraction"] < 1.0)
    assert closing["floor"] == "2"
    await feed.until(lambda t: t["door_fraction"] == 0.0)
    going = await feed.until(lambda t: t["moving"])
    assert going["direction"] == "down"
    # 10-11: it travels down without stopping, the door opens at -1
    arrival = await feed.until(lambda t: t["door_fraction"] > 0)
    assert arrival["floor"] == "-1" and arrival["position_m"] == -3.5
    descent = [t for t in feed.seen if t["t"] > going["t"] and t["t"] < arrival["t"]]
    positions = [t["position_m"] for t in descent]
    assert positions == sorted(positions, reverse=True)
    assert all(t["door_fraction"] == 0.0 for t in descent)

    # 12-14: KeepOpen while the robot leaves, then Close
    await adapter.hold_door()
    await feed.until(level_open("-1"))
    assert all(level_open("-1")(t) for t in await feed.during(0.4))
    await adapter.release_door()
    await feed.until(lambda t: t["floor"] == "-1" and t["door_fraction"] == 0.0)
    assert [line for _, line in emulator.cars["E1"].device.commands] == [
        "FLOOR 2", "KEEPOPEN", "FLOOR -1", "CLOSE", "KEEPOPEN", "CLOSE",
    ]  # fmt: skip


@pytest.mark.parametrize("ride", [(True, 10.0, 11, 50.0)], indirect=True)
async def test_people_stop_the_car_on_the_way_and_feedback_tells(
    ride: tuple[Emulator, TcpAdapter, TruthFeed],
) -> None:
    """The paper's failure: the door opens first at a floor that is not the destination.

    With a feedback device the adapter reports the floor, so the broker can tell the robot to
    stay in the car; the ground truth confirms the floor it reported.
    """
    emulator, adapter, feed = ride
    sim = emulator.cars["E1"].sim
    stops_seen: list[tuple[str | None, str | None]] = []
    for target in ("3", "-1", "3", "-1"):  # rides between the end floors; people call on the way
        await adapter.press_floor(target)
        while True:
            truth = await feed.until(lambda t: t["door_fraction"] > 0 and not t["moving"])
            state: DeviceState = await _settled(adapter, truth["floor"])
            stops_seen.append((truth["floor"], state.floor))
            if truth["floor"] == target:
                break
            await feed.until(lambda t: t["moving"])
        if any(floor not in ("3", "-1") for floor, _ in stops_seen):
            break
    intermediate = [s for s in stops_seen if s[0] not in ("3", "-1")]
    assert intermediate, f"no intermediate stop with {sim.rate_per_min}/min"
    assert all(truth == reported for truth, reported in stops_seen)
    assert adapter.state.health is AdapterHealth.CONNECTED


async def _settled(adapter: TcpAdapter, floor: str | None) -> DeviceState:
    async with asyncio.timeout(5):
        changes = adapter.changes()
        if adapter.state.floor == floor:
            return adapter.state
        async for state in changes:
            if state.floor == floor:
                return state
    raise AssertionError("adapter closed")
