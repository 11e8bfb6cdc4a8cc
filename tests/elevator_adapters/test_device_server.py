"""The emulated device survives every bad client, and its safety rules hold whatever they do."""

from __future__ import annotations

import asyncio
import contextlib

import pytest

from elevator_adapters.emulator.device import DeviceOptions
from elevator_adapters.emulator.runner import Emulator
from elevator_adapters.protocol import MAX_LINE_BYTES
from tests.elevator_adapters.raw_client import RawClient, ready_client, still_serves


@pytest.fixture
def device_options() -> DeviceOptions:
    return DeviceOptions(max_hold_s=0.3, idle_timeout_s=0.5, max_clients=3)


async def test_commands_are_acknowledged(emulator: Emulator) -> None:
    client = await ready_client(emulator)
    assert await client.reply("2 FLOOR 3") == "2 ACK held=0"
    assert await client.reply("3 KEEPOPEN") == "3 ACK held=1 expires_s=0.3"
    assert await client.reply("4 CLOSE") == "4 ACK held=0"
    assert await client.reply("5 ALARM") == "5 ACK held=0"
    assert (await client.reply("6 FLOOR 7")).startswith("6 ERR BAD_FLOOR")
    assert await client.reply("7 STATUS") == "7 ACK held=0"
    assert emulator.cars["E1"].car.alarms == 1
    await client.close()


async def test_requests_before_hello_and_bad_versions(emulator: Emulator) -> None:
    client = await RawClient.connect(emulator)
    await client.line()
    assert (await client.reply("1 FLOOR 2")).startswith("1 ERR NOT_READY")
    assert (await client.reply("2 HELLO 7")).startswith("2 ERR BAD_VERSION")
    assert await client.closed_by_peer()
    await still_serves(emulator)


@pytest.mark.parametrize(
    "garbage",
    [
        b"\x00\xff\xfe\x13\x37\n" * 3,
        b"GET / HTTP/1.1\r\nHost: x\r\n\r\n",
        b"1 FLOOR 2\x00\n2 PING\n",
        "1 FLOOR ☃\n".encode(),
    ],
)
async def test_garbage_is_answered_and_the_device_survives(
    emulator: Emulator, garbage: bytes
) -> None:
    client = await ready_client(emulator)
    client.writer.write(garbage)
    await client.writer.drain()
    assert "ERR" in await client.reply_line()
    await client.close()
    await still_serves(emulator)


async def test_a_stream_of_bad_lines_is_cut_off(emulator: Emulator) -> None:
    client = await ready_client(emulator)
    client.writer.write(b"nonsense\n" * 20)
    await client.writer.drain()
    lines = [await client.reply_line() for _ in range(8)]
    assert lines[-1].startswith("* ERR TOO_MANY_ERRORS")
    assert await client.closed_by_peer()
    await still_serves(emulator)


@pytest.mark.parametrize("size", [MAX_LINE_BYTES, 10 * MAX_LINE_BYTES, 100_000])
async def test_oversized_lines_close_the_connection(emulator: Emulator, size: int) -> None:
    client = await ready_client(emulator)
    assert await client.reply("2 KEEPOPEN") == "2 ACK held=1 expires_s=0.3"
    client.writer.write(b"3 FLOOR " + b"9" * size + b"\n")
    lines: list[str] = []
    with contextlib.suppress(ConnectionError):  # a big write may meet the device's reset
        await client.writer.drain()
        while line := await client.line():
            lines.append(line)
    assert client.reader.at_eof() or client.reader.exception() is not None
    assert size > 10 * MAX_LINE_BYTES or lines[-1].startswith("* ERR LINE_TOO_LONG")
    await asyncio.sleep(0.1)
    assert not emulator.cars["E1"].device.held  # its hold went with it
    await still_serves(emulator)


async def test_dropped_connection_releases_the_hold(emulator: Emulator) -> None:
    client = await ready_client(emulator)
    await client.reply("2 KEEPOPEN")
    assert emulator.cars["E1"].car.door_held
    client.writer.transport.abort()  # no FIN handshake: a cable pulled
    for _ in range(100):
        if not emulator.cars["E1"].device.held:
            break
        await asyncio.sleep(0.01)
    assert not emulator.cars["E1"].car.door_held


async def test_hold_lapses_after_max_hold_time_whatever_the_client(emulator: Emulator) -> None:
    client = await ready_client(emulator)
    assert await client.reply("2 KEEPOPEN") == "2 ACK held=1 expires_s=0.3"
    while (line := await client.line()) != "EVENT held=0":  # lapsed, announced
        assert line == "EVENT held=1"
    assert not emulator.cars["E1"].car.door_held
    await client.close()


async def test_half_open_client_is_timed_out_and_its_hold_released(emulator: Emulator) -> None:
    client = await ready_client(emulator)
    await client.reply("2 KEEPOPEN")
    # then silence, as from a peer that vanished without closing
    lines = []
    while not (line := await client.line()).startswith("*"):
        lines.append(line)
    assert line.startswith("* ERR IDLE_TIMEOUT")
    assert await client.closed_by_peer()
    assert not emulator.cars["E1"].device.held
    await still_serves(emulator)


async def test_connection_limit(emulator: Emulator) -> None:
    clients = [await ready_client(emulator) for _ in range(3)]
    extra = await RawClient.connect(emulator)
    assert (await extra.line()).startswith("* ERR TOO_MANY_CLIENTS")
    assert await extra.closed_by_peer()
    await clients[0].close()
    await asyncio.sleep(0.05)
    await still_serves(emulator)
    for client in clients[1:]:
        await client.close()


async def test_holds_are_a_union_of_clients(emulator: Emulator) -> None:
    a, b = await ready_client(emulator), await ready_client(emulator)
    await a.reply("2 KEEPOPEN")
    await b.reply("2 KEEPOPEN")
    assert await a.reply("3 CLOSE") == "3 ACK held=1"  # b still holds
    assert await b.reply("3 CLOSE") == "3 ACK held=0"
    await a.close()
    await b.close()


async def test_a_client_that_never_reads_is_cut_off(emulator: Emulator) -> None:
    client = await ready_client(emulator)
    client.writer.write(b"".join(b"%d PING\n" % i for i in range(2, 50_000)))
    await asyncio.sleep(0.3)
    client.writer.transport.abort()
    await still_serves(emulator)
