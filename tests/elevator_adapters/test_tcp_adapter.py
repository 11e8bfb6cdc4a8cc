"""The TCP adapter over real loopback TCP: commands, holds, and recovery from every failure."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
from collections.abc import AsyncIterator, Awaitable, Callable

import pytest

from elevator_adapters.base import (
    AdapterHealth,
    AdapterOptions,
    DeviceState,
    DoorState,
    ElevatorAdapter,
)
from elevator_adapters.emulator.runner import Emulator
from elevator_adapters.exceptions import (
    AdapterClosed,
    AdapterError,
    CommandTimeout,
    ConnectionLost,
    DeviceUnavailable,
    InvalidFloor,
    SendQueueFull,
)
from elevator_adapters.factory import open_adapter
from elevator_adapters.null import NullAdapter
from elevator_adapters.tcp import TcpAdapter
from site_model import Site, TcpAdapterSpec
from tests.elevator_adapters.conftest import FAST, free_port, with_elevator

FLOORS = ("-1", "0", "1", "2", "3")


def adapter_at(port: int, **options: object) -> TcpAdapter:
    return TcpAdapter("E1", "127.0.0.1", port, FLOORS, options=dataclasses.replace(FAST, **options))


async def until(
    adapter: ElevatorAdapter, predicate: Callable[[DeviceState], bool], bound_s: float = 5.0
) -> DeviceState:
    """The first state satisfying `predicate`; fails if none comes within `bound_s`."""
    changes = adapter.changes()
    if predicate(adapter.state):
        return adapter.state
    async with asyncio.timeout(bound_s):
        async for state in changes:
            if predicate(state):
                return state
    raise AssertionError(f"adapter closed before the state came; last: {adapter.state}")


def connected(state: DeviceState) -> bool:
    return state.health is AdapterHealth.CONNECTED


@pytest.fixture
async def adapter(emulator: Emulator) -> AsyncIterator[TcpAdapter]:
    async with adapter_at(emulator.port("E1")) as adapter:
        await until(adapter, connected)
        yield adapter


async def test_commands_reach_the_device(emulator: Emulator, adapter: TcpAdapter) -> None:
    device = emulator.cars["E1"].device
    await adapter.press_floor("2")
    await adapter.hold_door()
    assert adapter.state.door_held and device.held
    await adapter.release_door()
    assert not adapter.state.door_held and not device.held
    await adapter.alarm()
    assert [line for _, line in device.commands] == ["FLOOR 2", "KEEPOPEN", "CLOSE", "ALARM"]
    assert adapter.capabilities.max_hold_s == 2.0  # learnt from the device's HELLO
    assert adapter.state.door is DoorState.unknown and adapter.state.floor is None


async def test_invalid_floor_is_refused_before_sending(
    emulator: Emulator, adapter: TcpAdapter
) -> None:
    with pytest.raises(InvalidFloor):
        await adapter.press_floor("7")
    assert emulator.cars["E1"].device.commands == []


async def test_device_restarted_while_holding_the_door(
    emulator: Emulator, adapter: TcpAdapter
) -> None:
    server = emulator.cars["E1"].server
    assert server is not None
    await adapter.hold_door()
    await server.aclose()  # the device reboots: every connection and hold is gone
    assert not emulator.cars["E1"].device.held
    lost = await until(adapter, lambda s: s.health is not AdapterHealth.CONNECTED)
    assert not lost.door_held
    await server.start()
    await until(adapter, lambda s: connected(s) and s.door_held)
    assert emulator.cars["E1"].device.held  # the hold was re-asserted
    await adapter.release_door()
    assert not emulator.cars["E1"].device.held


async def test_dropped_connection_recovers(emulator: Emulator, adapter: TcpAdapter) -> None:
    server = emulator.cars["E1"].server
    assert server is not None
    server.drop_all()
    await until(adapter, lambda s: s.health is AdapterHealth.DEGRADED)
    await until(adapter, connected)
    await adapter.press_floor("1")


async def test_unreachable_device_is_reported_unavailable() -> None:
    async with adapter_at(free_port()) as adapter:
        state = await until(adapter, lambda s: s.health is AdapterHealth.UNAVAILABLE)
        assert "cannot connect" in (state.last_error or "")
        with pytest.raises(DeviceUnavailable):
            await adapter.press_floor("1")  # fails at once, no timeout to wait for


async def test_commands_wait_for_a_connection_then_go(site: Site) -> None:
    port = free_port()
    async with adapter_at(port, command_timeout_s=3.0, unavailable_after_s=3.0) as adapter:
        press = asyncio.create_task(adapter.press_floor("3"))
        await asyncio.sleep(0.2)  # queued while nothing listens
        async with Emulator(site, bind_port_override=port, speedup=20) as emu:
            await press
            assert [line for _, line in emu.cars["E1"].device.commands] == ["FLOOR 3"]


async def test_slow_acknowledgements(emulator: Emulator, adapter: TcpAdapter) -> None:
    device = emulator.cars["E1"].device
    device.options = dataclasses.replace(device.options, ack_delay_s=0.6)
    with pytest.raises((CommandTimeout, ConnectionLost)):  # its own timeout, or a PING's
        await adapter.press_floor("2")
    await until(adapter, lambda s: s.health is AdapterHealth.UNAVAILABLE)
    device.options = dataclasses.replace(device.options, ack_delay_s=0.0)
    await until(adapter, connected)
    await adapter.press_floor("2")


async def test_send_queue_is_bounded() -> None:
    async with adapter_at(free_port(), queue_size=2, unavailable_after_s=2.0) as adapter:
        waiting = [asyncio.create_task(adapter.press_floor("1")) for _ in range(2)]
        await asyncio.sleep(0)
        with pytest.raises(SendQueueFull):
            await adapter.press_floor("2")
        results = await asyncio.gather(*waiting, return_exceptions=True)
        assert all(isinstance(r, CommandTimeout) for r in results)


async def test_hold_is_renewed_before_the_device_lets_go(
    emulator: Emulator, adapter: TcpAdapter
) -> None:
    device = emulator.cars["E1"].device
    device.options = dataclasses.replace(device.options, max_hold_s=0.3)
    await adapter.hold_door()  # this KEEPOPEN's ack says expires_s=0.3 ...
    assert adapter.capabilities.max_hold_s == 0.3
    for _ in range(10):  # ... so for a second the adapter keeps renewing it
        await asyncio.sleep(0.1)
        assert device.held
    renewals = [line for _, line in device.commands if line == "KEEPOPEN"]
    assert len(renewals) >= 3
    await adapter.release_door()


async def test_aclose_releases_the_hold_at_once(emulator: Emulator) -> None:
    adapter = adapter_at(emulator.port("E1"))
    async with adapter:
        await adapter.hold_door()
        assert emulator.cars["E1"].device.held
    assert not emulator.cars["E1"].device.held
    assert adapter.state.health is AdapterHealth.CLOSED
    with pytest.raises(AdapterClosed):
        await adapter.press_floor("1")


async def test_several_consumers_see_every_change(emulator: Emulator) -> None:
    adapter = adapter_at(emulator.port("E1"))
    seen: list[list[tuple[AdapterHealth, bool]]] = [[], []]

    async def consume(into: list[tuple[AdapterHealth, bool]]) -> None:
        async for state in adapter.changes():
            into.append((state.health, state.door_held))

    async with adapter:
        consumers = [asyncio.create_task(consume(s)) for s in seen]
        await until(adapter, connected)
        await adapter.hold_door()
        await adapter.release_door()
    await asyncio.gather(*consumers)  # the iterations end with the adapter
    expected = [
        (AdapterHealth.CONNECTED, False),
        (AdapterHealth.CONNECTED, True),
        (AdapterHealth.CONNECTED, False),
        (AdapterHealth.CLOSED, False),
    ]
    assert seen == [expected, expected]


async def test_feedback_device_reports_floor_and_door(site: Site) -> None:
    spec = TcpAdapterSpec(type="tcp", host="127.0.0.1", port=free_port())
    site = with_elevator(site, feedback=True, adapter=spec)
    async with (
        Emulator(site, speedup=20),
        open_adapter(site.elevator("E1"), options=FAST) as adapter,
    ):
        state = await until(adapter, connected)
        assert adapter.capabilities.floor_feedback and adapter.capabilities.door_feedback
        assert state.floor == "0" and state.door is DoorState.closed
        await adapter.press_floor("2")
        moving = await until(adapter, lambda s: s.floor is None)
        assert moving.pressed_floors == {"2"}
        await until(adapter, lambda s: s.floor == "2" and s.door is DoorState.open)


def test_open_adapter_builds_what_the_site_names(site: Site) -> None:
    tcp = open_adapter(site.elevator("E1"))
    assert isinstance(tcp, TcpAdapter) and (tcp.host, tcp.port) == ("127.0.0.1", 7101)
    assert not tcp.capabilities.floor_feedback
    assert isinstance(open_adapter(site.elevator("E2")), NullAdapter)


async def test_null_adapter_is_always_unavailable(site: Site) -> None:
    async with open_adapter(site.elevator("E2")) as adapter:
        assert adapter.state.health is AdapterHealth.UNAVAILABLE
        for command in (adapter.hold_door, adapter.release_door, adapter.alarm):
            with pytest.raises(DeviceUnavailable):
                await command()
        with pytest.raises(DeviceUnavailable):
            await adapter.press_floor("1")
    assert adapter.state.health is AdapterHealth.CLOSED


# -- misbehaving devices: a hand-written server stands in for the device ----------------------

Handler = Callable[[asyncio.StreamReader, asyncio.StreamWriter], Awaitable[None]]
HELLO = b"HELLO versions=1 device=E1 floors=-1,0,1,2,3 feedback=0 max_hold_s=30 idle_s=15\n"


@contextlib.asynccontextmanager
async def fake_device(handler: Handler) -> AsyncIterator[tuple[int, list[int]]]:
    """A TCP server running `handler` per connection; yields its port and a connection count."""
    count = [0]
    tasks: set[asyncio.Task[None]] = set()
    writers: set[asyncio.StreamWriter] = set()

    async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        count[0] += 1
        tasks.add(asyncio.current_task())  # type: ignore[arg-type]
        writers.add(writer)
        with contextlib.suppress(ConnectionError, asyncio.IncompleteReadError):
            await handler(reader, writer)
        writer.transport.abort()

    server = await asyncio.start_server(serve, "127.0.0.1", 0)
    try:
        yield server.sockets[0].getsockname()[1], count
    finally:
        server.close()
        for writer in writers:
            writer.transport.abort()  # ends the handlers: their reads see the end
        await asyncio.gather(*tasks, return_exceptions=True)
        await server.wait_closed()


async def answer_hello_then(
    reader: asyncio.StreamReader, writer: asyncio.StreamWriter, after: bytes | None
) -> None:
    writer.write(HELLO)
    line = await reader.readline()
    writer.write(line.split(b" ")[0] + b" ACK version=1 held=0\n")
    if after is not None:
        writer.write(after)
    await writer.drain()
    while await reader.readline():  # read and never answer: a hung device
        pass


@pytest.mark.parametrize(
    "after",
    [
        None,  # half-open: the device answers HELLO, then nothing (no PONG, no ACK)
        b"\x00\xffgarbage\xfe\n",
        b"EVENT held=1 " + b"x" * 2000 + b"\n",  # oversized line from the device
        b"HELLO versions=1\n",  # a second greeting
        b"* ERR INTERNAL servo jammed\n",  # the device hangs up on us
    ],
    ids=["half-open", "garbage", "oversized", "second-hello", "device-error"],
)
async def test_misbehaving_device_is_reported_unavailable(after: bytes | None) -> None:
    async with (
        fake_device(lambda r, w: answer_hello_then(r, w, after)) as (port, count),
        adapter_at(port) as adapter,
    ):
        state = await until(adapter, lambda s: s.health is AdapterHealth.UNAVAILABLE)
        assert count[0] >= 2  # it kept trying
        assert state.last_error
        with pytest.raises(AdapterError):
            await adapter.press_floor("1")


async def test_device_of_another_protocol_version() -> None:
    async def newer(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        writer.write(b"HELLO versions=2,3 device=E1\n")
        await writer.drain()
        await reader.read()

    async with fake_device(newer) as (port, _), adapter_at(port) as adapter:
        state = await until(adapter, lambda s: s.health is AdapterHealth.UNAVAILABLE)
        assert "version" in (state.last_error or "")


async def test_silent_server_never_greets() -> None:
    async def silent(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        await reader.read()

    async with fake_device(silent) as (port, _), adapter_at(port) as adapter:
        await until(adapter, lambda s: s.health is AdapterHealth.UNAVAILABLE)


def test_options_defaults_are_sane() -> None:
    options = AdapterOptions()
    assert options.keepalive_s * 2 < 15  # well inside the device's default idle timeout
    assert options.hold_renew_fraction < 1


async def test_keepalive_fits_a_device_with_a_short_idle_timeout(emulator: Emulator) -> None:
    device = emulator.cars["E1"].device
    device.options = dataclasses.replace(device.options, idle_timeout_s=0.6)
    async with adapter_at(emulator.port("E1"), keepalive_s=5.0) as adapter:  # 5 s > 0.6 s
        await until(adapter, connected)
        healths = []
        for _ in range(15):  # 1.5 s: never idle-cut nor stale (PINGs every idle_s / 3)
            await asyncio.sleep(0.1)
            healths.append(adapter.state.health)
        assert set(healths) == {AdapterHealth.CONNECTED}
        assert device.stalest() is None


async def test_a_full_device_is_retried_then_joined(emulator: Emulator) -> None:
    device = emulator.cars["E1"].device
    device.options = dataclasses.replace(device.options, max_clients=1, idle_timeout_s=60.0)
    reader, writer = await asyncio.open_connection("127.0.0.1", emulator.port("E1"))
    await reader.readline()
    writer.write(b"1 HELLO 1\n")  # a live session holds the only slot
    async with adapter_at(emulator.port("E1")) as adapter:
        state = await until(adapter, lambda s: "TOO_MANY_CLIENTS" in (s.last_error or ""))
        assert state.health is not AdapterHealth.CONNECTED
        writer.close()  # the slot frees: the adapter's next attempt gets it
        await until(adapter, connected)
    await writer.wait_closed()
