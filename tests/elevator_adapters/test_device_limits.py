"""The device's limits over real loopback TCP (issue 8): pipelining, memory, slow readers,
admission, idle timeout. Bounds are behaviour bounds (a state reached within N s), not timings.
"""

from __future__ import annotations

import asyncio
import dataclasses
import gc
import socket
import sys
import tracemalloc
from collections.abc import AsyncIterator
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from elevator_adapters.emulator.car import Car, CarParams
from elevator_adapters.emulator.device import Device, DeviceOptions
from elevator_adapters.emulator.runner import Emulator
from elevator_adapters.emulator.simulation import CarSimulation
from elevator_adapters.emulator.tcp_server import DeviceServer
from elevator_adapters.protocol import MAX_LINE_BYTES
from site_model import Site
from tests.elevator_adapters.conftest import with_elevator
from tests.elevator_adapters.raw_client import RawClient, ready_client


@pytest.fixture
def device_options() -> DeviceOptions:
    return DeviceOptions(max_hold_s=60.0, idle_timeout_s=2.0, max_clients=3)


def server_of(emulator: Emulator) -> DeviceServer:
    server = emulator.cars["E1"].server
    assert server is not None
    return server


async def replies(client: RawClient, count: int) -> list[str]:
    """The next `count` replies (events skipped); fewer if the device hangs up."""
    got: list[str] = []
    while len(got) < count and (line := await client.line()):
        if not line.startswith("EVENT"):
            got.append(line)
    return got


async def eventually(predicate: Any, bound_s: float) -> None:
    """Polls `predicate` (a count of the server's) until true; fails after `bound_s`."""
    async with asyncio.timeout(bound_s):
        while not predicate():  # noqa: ASYNC110  (no event to wait on: the state is polled)
            await asyncio.sleep(0.02)


# -- pipelining: answered in order, with back-pressure, however many ---------------------------


@pytest.mark.parametrize(("count", "per_write"), [(65, 65), (600, 1), (5000, 5000)])
async def test_pipelined_requests_are_all_answered_in_order(
    emulator: Emulator, count: int, per_write: int
) -> None:
    client = await ready_client(emulator)
    lines = [b"%d STATUS\n" % i for i in range(2, 2 + count)]
    for start in range(0, count, per_write):
        client.writer.write(b"".join(lines[start : start + per_write]))
        await client.writer.drain()
    got = await replies(client, count)
    assert got == [f"{i} ACK held=0" for i in range(2, 2 + count)]


# -- memory: nothing kept per request ----------------------------------------------------------


async def test_memory_does_not_grow_per_request(emulator: Emulator) -> None:
    """20,000 requests of the verbs that leaked (PING did not) on one connection."""
    client = await ready_client(emulator)
    verbs = ["STATUS", "FLOOR 2", "ALARM", "KEEPOPEN", "CLOSE"]
    batch = b"".join(b"%d %s\n" % (i, verbs[i % len(verbs)].encode()) for i in range(25))

    async def requests(count: int) -> None:
        for _ in range(count // 25):
            client.writer.write(batch)
            await client.writer.drain()
            assert len(await replies(client, 25)) == 25

    await requests(2_000)  # warm-up: caches, buffers, the bounded command log
    gc.collect()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        await requests(20_000)
        gc.collect()
        growth = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert growth / 20_000 < 8  # bytes per request (it was 122-138: every command was kept)


# -- slow readers: cut off and forgotten, nothing left behind ----------------------------------


@pytest.fixture
async def feedback_emulator(site: Site, device_options: DeviceOptions) -> AsyncIterator[Emulator]:
    site = with_elevator(site, feedback=True)
    async with Emulator(
        site, bind_port_override=0, speedup=20.0, device_options=device_options, seed=1
    ) as emu:
        yield emu


async def stalled_client(emulator: Emulator) -> RawClient:
    """A ready client with a tiny receive buffer that stops reading."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.setblocking(False)
    await asyncio.get_running_loop().sock_connect(sock, ("127.0.0.1", emulator.port("E1")))
    client = RawClient(*await asyncio.open_connection(sock=sock))
    await client.line()
    assert (await client.reply("1 HELLO 1")).startswith("1 ACK")
    client.writer.transport.pause_reading()  # type: ignore[attr-defined]
    return client


async def toggle_hold(client: RawClient, times: int) -> None:
    """`times` KEEPOPEN + CLOSE pairs: two events each to every session."""
    for _ in range(0, times, 10):
        client.writer.write(b"".join(b"%d KEEPOPEN\n%d CLOSE\n" % (i, i) for i in range(10)))
        await client.writer.drain()
        assert len(await replies(client, 20)) == 20


@pytest.mark.parametrize(
    "toggles",
    [20, 800, 3000],  # events to it: flushed at once; more than the socket holds; > 64 KiB
    ids=["idle-timeout", "idle-timeout-full-socket", "too-far-behind"],
)
async def test_a_slow_reader_is_cut_and_forgotten(
    feedback_emulator: Emulator, toggles: int
) -> None:
    errors: list[dict[str, Any]] = []
    asyncio.get_running_loop().set_exception_handler(lambda _, context: errors.append(context))
    server, device = server_of(feedback_emulator), feedback_emulator.cars["E1"].device
    slow = await stalled_client(feedback_emulator)
    other = await ready_client(feedback_emulator)
    await toggle_hold(other, toggles)

    async def keep_alive() -> None:
        while True:
            await asyncio.sleep(0.2)
            other.writer.write(b"0 PING\n")

    pinging = asyncio.create_task(keep_alive())
    try:  # its session ends (cut off, or idle_s = 2 s), its connection within FLUSH_S = 1 s
        await eventually(lambda: server.connections == 1, bound_s=6.0)
        assert len(device.sessions) == 1
        slow.writer.transport.resume_reading()  # type: ignore[attr-defined]
        async with asyncio.timeout(5):
            while await slow.reader.read(1 << 16):  # what it gets, then EOF
                pass
        await asyncio.sleep(0.1)
        assert server.connections == 1 and errors == []
    finally:
        pinging.cancel()
        await asyncio.gather(pinging, return_exceptions=True)


# -- admission: settable limit, stale sessions make room, a reconnect is never refused ---------


async def trickle(emulator: Emulator) -> RawClient:
    """A client that sends its HELLO one byte every 0.1 s, slower than a line per idle_s."""
    client = await RawClient.connect(emulator)
    assert (await client.line()).startswith("HELLO")

    async def dribble() -> None:
        for byte in b"1 HELLO 1 client=" + b"x" * 60:
            if client.writer.transport.is_closing():
                return
            client.writer.write(bytes([byte]))
            await asyncio.sleep(0.1)

    _dribblers.append(asyncio.create_task(dribble()))
    return client


_dribblers: list[asyncio.Task[None]] = []


@pytest.fixture(autouse=True)
async def stop_dribblers() -> AsyncIterator[None]:
    yield
    for task in _dribblers:
        task.cancel()
    await asyncio.gather(*_dribblers, return_exceptions=True)
    _dribblers.clear()


async def test_tricklers_do_not_lock_a_newcomer_out(emulator: Emulator) -> None:
    slow = [await trickle(emulator) for _ in range(3)]  # every slot, none past HELLO
    newcomer = await ready_client(emulator)  # admitted at once: the oldest trickler goes
    assert (await slow[0].line()).startswith("* ERR TOO_MANY_CLIENTS evicted")
    assert await slow[0].closed_by_peer()
    assert await newcomer.reply("2 PING") == "2 PONG"


async def test_a_silent_session_makes_room_but_a_live_one_does_not(emulator: Emulator) -> None:
    clients = [await ready_client(emulator) for _ in range(3)]
    refused = await RawClient.connect(emulator)  # all three just spoke: no room
    assert (await refused.line()).startswith("* ERR TOO_MANY_CLIENTS at most 3")
    await asyncio.sleep(1.3)  # > idle_s / 2 = 1 s without a request: stale (idle_s is 2 s)
    for client in clients[1:]:
        assert await client.reply("5 PING") == "5 PONG"
    newcomer = await ready_client(emulator)  # takes the silent one's slot
    assert (await clients[0].reply_line()).startswith("* ERR TOO_MANY_CLIENTS evicted")
    assert await newcomer.reply("2 PING") == "2 PONG"


_RECONNECTS = r"""
import socket, sys
port = int(sys.argv[1])
def session():
    s = socket.create_connection(("127.0.0.1", port))
    first = s.makefile("rb").readline()
    if b"TOO_MANY" in first:
        s.close()
        return None
    s.sendall(b"1 HELLO 1\n2 PING\n2 PING\n")  # and do not wait for the replies
    return s
s, refused = session(), 0
for _ in range(500):
    if s is not None:  # a reset, the fastest close there is
        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\0\0\0\0\0\0\0")
        s.close()
    s = session()
    refused += s is None
print(refused)
"""


async def test_a_fast_reconnect_is_never_refused(emulator: Emulator) -> None:
    others = [await ready_client(emulator) for _ in range(2)]  # one slot of 3 is left
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-c", _RECONNECTS, str(emulator.port("E1")), stdout=asyncio.subprocess.PIPE
    )
    out, _ = await process.communicate()
    assert out.decode().strip() == "0"  # refused of 500 (it was 245-247)
    for client in others:
        assert await client.reply("3 PING") == "3 PONG"


async def test_the_client_limit_is_settable(site: Site) -> None:
    options = DeviceOptions(max_clients=1, idle_timeout_s=2.0)
    async with Emulator(site, bind_port_override=0, device_options=options) as emu:
        first = await ready_client(emu)
        assert "max_clients=1" in emu.cars["E1"].device.greeting()
        second = await RawClient.connect(emu)
        assert (await second.line()).startswith("* ERR TOO_MANY_CLIENTS at most 1")
        await first.close()
        await ready_client(emu)


# -- the idle timeout counts from the last byte ------------------------------------------------


async def test_idle_timeout_counts_from_the_last_byte(emulator: Emulator) -> None:
    device = emulator.cars["E1"].device
    device.options = dataclasses.replace(device.options, idle_timeout_s=1.0)
    client = await ready_client(emulator)
    for byte in b"2 PING":  # 2.4 s for one line, never 1 s without a byte
        client.writer.write(bytes([byte]))
        await asyncio.sleep(0.4)
    assert await client.reply("") == "2 PONG"
    assert (await client.line()).startswith("* ERR IDLE_TIMEOUT")  # then silence: cut


# -- replies never exceed the max_line the device announces ---------------------------------

_FLOORS = ("-1", "0", "1", "2", "3")


def pure_device(floors: tuple[str, ...] = _FLOORS) -> Device:
    params = CarParams(floors=floors, elevations=tuple(3.0 * i for i in range(len(floors))))
    return Device("E1", CarSimulation(Car(params), seed=1), clock=lambda: 0.0, feedback=True)


@given(st.text(st.characters(min_codepoint=0x20, max_codepoint=0x7E), max_size=511))
def test_every_reply_fits_in_max_line(text: str) -> None:
    device = pure_device()
    session = device.open_session(lambda _: None)
    assert session is not None
    device.handle(session, b"1 HELLO 1\n")
    for line in (text, "1 FLOOR " + "9" * 503, "1 " + "J" * 509):  # 512-byte requests too
        reply, _ = device.handle(session, line.encode() + b"\n")
        assert len(reply.encode()) + 1 <= MAX_LINE_BYTES  # (it was 540)


def test_a_car_whose_lines_cannot_fit_is_refused() -> None:
    with pytest.raises(ValueError, match=r"too many floors|not a valid protocol line"):
        pure_device(tuple(f"floor-{i:03d}-" + "x" * 50 for i in range(12)))
