"""`bench.car_process`: the benchmark's cars in their own process, and how their door changes
are matched with the robots' receipts across the two processes."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import pytest
import yaml

from bench.broker_load import tower
from bench.car_process import CarProcess, event_latencies
from elevator_adapters.base import AdapterHealth
from elevator_adapters.tcp import TcpAdapter


def test_each_change_is_matched_with_its_first_receipt_before_the_next_change() -> None:
    sent = [
        ("E0", "opening", 1.000),
        ("E0", "open", 1.100),
        ("E0", "closing", 1.500),  # overtaken: no robot saw it before "closed"
        ("E0", "closed", 1.510),
        ("E1", "opening", 1.000),
    ]
    received = [
        ("E0", "closed", 0.990),  # before the change: not its publication
        ("E1", "opening", 1.004),
        ("E0", "opening", 1.002),
        ("E0", "open", 1.130),
        ("E0", "opening", 1.140),  # a stale copy: "opening" was matched already
        ("E0", "closed", 1.520),
    ]
    latencies = event_latencies(sent, received)
    assert sorted(round(ms, 3) for ms in latencies) == [2.0, 4.0, 10.0, 30.0]


def test_a_change_never_received_is_not_counted() -> None:
    assert event_latencies([("E0", "open", 1.0)], [("E0", "closed", 1.1)]) == []
    assert event_latencies([("E0", "open", 1.0)], [("E1", "open", 1.1)]) == []


@pytest.mark.timeout(60)
async def test_the_cars_process_serves_the_devices_and_stamps_what_they_send(
    tmp_path: Path,
) -> None:
    site = tmp_path / "site.yaml"
    site.write_text(yaml.safe_dump(tower(2, 3)))
    with (tmp_path / "cars.log").open("w") as log:
        async with CarProcess(site, 1, log) as cars:
            assert sorted(cars.ports) == ["E000", "E001"]
            adapter = TcpAdapter("E000", "127.0.0.1", cars.ports["E000"], ("0", "1", "2"),
                                 feedback=True)  # fmt: skip
            changes = adapter.changes()  # every state from here on
            adapter.start()
            try:
                async with asyncio.timeout(30):
                    async for state in changes:
                        if state.health is AdapterHealth.CONNECTED:
                            break
                    await cars.measure(True)
                    before = time.perf_counter()
                    await adapter.press_floor("2")  # the car leaves floor 0, opens at floor 2
                    async for state in changes:
                        if (state.floor, state.door) == ("2", "open"):
                            break
                await cars.measure(False)
            finally:
                await adapter.aclose()
            sent = await cars.stop()
    doors = [door for car, door, _ in sent if car == "E000"]
    assert doors[-2:] == ["opening", "open"], sent
    assert all(car == "E000" for car, _, _ in sent)  # E001 was not called
    assert all(before <= at <= time.perf_counter() for _, _, at in sent)  # one clock
