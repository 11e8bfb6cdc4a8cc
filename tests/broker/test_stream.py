"""The event stream against real readers over TCP to the served broker (both back-ends).

- A reader that stops reading while events flow at a steady pace is told ``lagged`` once it
  resumes, and the ids and the ``dropped`` counts account for every event published.
- A robot's stream and a filtered one get ``: keepalive`` while events they do not see flow.
- A reader that reconnects with ``Last-Event-ID`` (header or ``last_event_id``) gets every
  event after it, then the live ones, with no gap and no duplicate; a robot only its rides.
- An id older than the history or of another broker process gets ``lagged`` first.

The readers are raw sockets (``RawReader``) with a small receive buffer, so that not reading
is not reading. Publishing goes through the app's `EventBus` with the broker's real car
snapshots, paced like a busy engine (ten events a millisecond at most).
"""

from __future__ import annotations

import asyncio
import json
import random
import socket
import uuid
from dataclasses import dataclass
from pathlib import Path

import pytest

from site_model import load_site

from .harness import Broker, make_token, running_broker, wait_for

RIDE = {"origin": "2", "destination": "0"}
SITE = load_site(Path(__file__).resolve().parents[2] / "examples/paper-building/site.yaml")


@dataclass
class Block:
    """One SSE block: a comment and/or fields."""

    comment: str | None = None
    id: int | None = None
    event: str | None = None
    data: str | None = None

    def json(self) -> dict:
        assert self.data is not None
        return json.loads(self.data)


class RawReader:
    """An SSE client on a plain non-blocking socket: reads only when asked to."""

    def __init__(self, sock: socket.socket) -> None:
        self._sock = sock
        self._buffer = b""
        self._loop = asyncio.get_running_loop()

    @classmethod
    async def open(
        cls, broker: Broker, token: str, *, query: str = "", headers: dict[str, str] | None = None
    ) -> RawReader:
        sock = socket.socket()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.setblocking(False)
        host, port = broker.url.removeprefix("http://").split(":")
        await asyncio.get_running_loop().sock_connect(sock, (host, int(port)))
        lines = [f"GET /api/v1/events{query} HTTP/1.0", f"Authorization: Bearer {token}"]
        lines += [f"{k}: {v}" for k, v in (headers or {}).items()]
        reader = cls(sock)
        await reader._loop.sock_sendall(sock, ("\r\n".join(lines) + "\r\n\r\n").encode())
        head = await reader._until(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 200"), head
        return reader

    async def _until(self, separator: bytes) -> bytes:
        while separator not in self._buffer:
            async with asyncio.timeout(15):
                chunk = await self._loop.sock_recv(self._sock, 65536)
            assert chunk, "the broker closed the stream"
            self._buffer += chunk
        part, self._buffer = self._buffer.split(separator, 1)
        return part

    async def block(self) -> Block:
        block = Block()
        for line in (await self._until(b"\n\n")).decode().split("\n"):
            name, _, value = line.partition(":")
            value = value.removeprefix(" ")
            if name == "":
                block.comment = value
            elif name == "id":
                block.id = int(value)
            elif name in ("event", "data"):
                setattr(block, name, value)
        return block

    async def events_until(self, last_id: int) -> list[Block]:
        """Every block up to the event (or lagged) with id `last_id`, comments left out."""
        blocks: list[Block] = []
        while not blocks or blocks[-1].id != last_id:
            block = await self.block()
            if block.event is not None:
                blocks.append(block)
        return blocks

    def close(self) -> None:
        self._sock.close()


async def publish(broker: Broker, n: int) -> int:
    """Publish `n` snapshots of the broker's cars, paced; returns the last id."""
    bus, engine = broker.app.state.bus, broker.app.state.engine
    cars = engine.cars()
    rng = random.Random(n)
    last = 0
    for i in range(n):
        last = bus.publish("elevator", rng.choice(cars)).id
        if i % 10 == 9:
            await asyncio.sleep(0.001)  # the pace of a busy engine, not a synchronisation
    return last


async def _connected(reader: RawReader) -> int:
    first = await reader.block()
    assert first.comment == "connected"
    assert first.id is not None
    return first.id


async def _true(value: bool) -> bool:
    return value


async def test_a_reader_that_stops_reading_is_told_it_lagged(empty_database_url) -> None:
    async with running_broker(empty_database_url, SITE) as broker:
        token = await make_token(broker.database_url, role="viewer")
        reader = await RawReader.open(broker, token, query="?kinds=elevator")
        try:
            start = await _connected(reader)
            last = await publish(broker, 4000)  # ~1.5 MB while the reader reads nothing
            blocks = await reader.events_until(last)
        finally:
            reader.close()
    lagged = [b for b in blocks if b.event == "lagged"]
    assert lagged, "a reader 4000 events behind was not told"
    position, seen = start, 0
    for block in blocks:
        assert block.id is not None and block.id > position
        if block.event == "lagged":
            assert block.json() == {"dropped": block.id - position}
        else:
            assert block.id == position + 1, "a gap no lagged event announced"
            seen += 1
        position = block.id
    assert seen + sum(b.json()["dropped"] for b in lagged) == last - start
    assert seen >= 1000  # the queue (BROKER_EVENTS__QUEUE_SIZE) reaches the reader in full


@pytest.mark.parametrize("who", ["robot", "filtered"])
async def test_keepalives_reach_a_quiet_stream_while_other_events_flow(
    empty_database_url, monkeypatch: pytest.MonkeyPatch, who: str
) -> None:
    monkeypatch.setenv("BROKER_EVENTS__KEEPALIVE_S", "0.2")
    async with running_broker(empty_database_url, SITE) as broker:
        if who == "robot":  # robots see only their own rides
            token, query = await make_token(broker.database_url, robot="amr-1"), ""
        else:
            token = await make_token(broker.database_url, role="viewer")
            query = "?kinds=ride"
        reader = await RawReader.open(broker, token, query=query)
        stop = asyncio.Event()

        async def flow() -> None:
            while not stop.is_set():
                await publish(broker, 20)

        publisher = asyncio.create_task(flow())
        try:
            positions = [await _connected(reader)]
            while len(positions) < 4:
                block = await reader.block()
                assert block.event is None, f"{who} stream got {block}"
                assert block.comment == "keepalive"
                positions.append(block.id)
        finally:
            stop.set()
            await publisher
            reader.close()
    assert positions == sorted(set(positions)), "no events went by between the keepalives"


async def test_a_reconnecting_reader_gets_every_event_after_its_last_once(
    empty_database_url,
) -> None:
    async with running_broker(empty_database_url, SITE) as broker:
        token = await make_token(broker.database_url, role="viewer")
        bus = broker.app.state.bus
        first = await RawReader.open(broker, token)
        try:
            start = await _connected(first)
            await publish(broker, 200)
            before = await first.events_until(start + 120)  # it read some, then it went away
        finally:
            first.close()
        await wait_for(lambda: _true(bus.subscribers == 0))
        await publish(broker, 300)  # missed while away
        publisher = asyncio.create_task(publish(broker, 400))  # and more while it reconnects
        try:
            again = await RawReader.open(broker, token, headers={"Last-Event-ID": str(start + 120)})
        finally:
            await publisher
        try:
            assert await _connected(again) == start + 120
            last = bus.last_id  # (the cars' own events may go on: read up to here)
            after = await again.events_until(last)
        finally:
            again.close()
    ids = [b.id for b in before + after]
    assert ids == list(range(start + 1, last + 1))  # no gap, no duplicate
    assert {b.event for b in before + after} == {"elevator"}


async def _rides_until_cancelled(reader: RawReader, ride_id: str) -> list[Block]:
    blocks: list[Block] = []
    while not blocks or (blocks[-1].json()["id"], blocks[-1].json()["state"]) != (
        ride_id,
        "cancelled",
    ):
        block = await reader.block()
        if block.event is not None:
            assert block.event == "ride", block
            blocks.append(block)
    return blocks


async def test_a_robot_is_replayed_its_own_rides_only(empty_database_url) -> None:
    async with running_broker(empty_database_url, SITE) as broker:
        tokens = {r: await make_token(broker.database_url, robot=r) for r in ("amr-1", "amr-2")}
        viewer = await RawReader.open(
            broker, await make_token(broker.database_url, role="viewer"), query="?kinds=ride"
        )
        try:
            start = await _connected(viewer)
            rides = {}
            for name, token in tokens.items():
                async with broker.client(token) as client:
                    body = {
                        "client_request_id": uuid.uuid4().hex,
                        "origin": "2",
                        "destination": "0",
                    }
                    answer = await client.post("/api/v1/rides", json=body)
                    assert answer.status_code == 201, answer.text
                    rides[name] = answer.json()["id"]
            await publish(broker, 50)
            reader = await RawReader.open(broker, tokens["amr-1"], query=f"?last_event_id={start}")
            try:
                assert await _connected(reader) == start
                async with broker.client(tokens["amr-1"]) as client:  # and a live one
                    cancel = await client.post(f"/api/v1/rides/{rides['amr-1']}/cancel", json={})
                    assert cancel.status_code == 200, cancel.text
                seen = await _rides_until_cancelled(reader, rides["amr-1"])
            finally:
                reader.close()
            everything = await _rides_until_cancelled(viewer, rides["amr-1"])
        finally:
            viewer.close()
    own = [b for b in everything if b.json()["robot_id"] == "amr-1"]
    assert [(b.id, b.data) for b in seen] == [(b.id, b.data) for b in own]
    assert [b.json()["state"] for b in seen][:2] == ["requested", "queued"]
    assert {b.json()["robot_id"] for b in everything} == {"amr-1", "amr-2"}


async def test_an_id_older_than_the_history_gets_lagged_then_live_events(
    empty_database_url, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("BROKER_EVENTS__REPLAY_SIZE", "100")
    async with running_broker(empty_database_url, SITE) as broker:
        token = await make_token(broker.database_url, role="viewer")
        first = await RawReader.open(broker, token)
        try:
            start = await _connected(first)
        finally:
            first.close()
        await publish(broker, 300)
        reader = await RawReader.open(broker, token, headers={"Last-Event-ID": str(start)})
        try:
            assert (await reader.block()).comment == "connected"
            lagged = await reader.block()
            live = await publish(broker, 1)
            blocks = await reader.events_until(live)
        finally:
            reader.close()
    assert lagged.event == "lagged"
    assert lagged.json() == {"dropped": lagged.id - start, "replay": "too_old"}
    assert lagged.id - start >= 300
    assert [(b.event, b.id) for b in blocks] == [("elevator", lagged.id + 1)]


async def test_an_id_of_another_broker_process_gets_lagged(empty_database_url) -> None:
    async with running_broker(empty_database_url, SITE) as broker:
        token = await make_token(broker.database_url, role="viewer")
        reader = await RawReader.open(broker, token)
        try:
            earlier = await _connected(reader)
        finally:
            reader.close()
    async with running_broker(empty_database_url, SITE) as broker:  # a restart
        for sent in (str(earlier), "not-an-id", str(2**62)):
            reader = await RawReader.open(broker, token, headers={"Last-Event-ID": sent})
            try:
                assert (await reader.block()).comment == "connected"
                lagged = await reader.block()
                live = await publish(broker, 1)
                blocks = await reader.events_until(live)
            finally:
                reader.close()
            assert lagged.event == "lagged"
            assert lagged.json() == {"dropped": None, "replay": "unknown_id"}
            assert lagged.id > earlier  # ids of a later process are larger
            assert [(b.event, b.id) for b in blocks] == [("elevator", lagged.id + 1)]


async def test_a_stopping_broker_ends_its_open_streams_instead_of_waiting_for_them(
    empty_database_url,
) -> None:
    async with asyncio.timeout(20):  # uvicorn alone would wait for the reader forever
        async with running_broker(empty_database_url, SITE) as broker:
            token = await make_token(broker.database_url, role="viewer")
            reader = await RawReader.open(broker, token)
            await _connected(reader)
    try:  # the stream ended: the reader gets the end of the connection
        async with asyncio.timeout(5):
            while await reader._loop.sock_recv(reader._sock, 65536):
                pass
    finally:
        reader.close()


async def test_a_rendering_bus_renders_each_event_once_and_keeps_only_its_rendering() -> None:
    from broker.events import EventBus, Rendered

    @dataclass(frozen=True)
    class FakeRide:
        id: str
        robot_id: str

    renders: list[tuple[str, object]] = []

    def render(kind: str, data: object) -> str:
        renders.append((kind, data))
        return json.dumps({"kind": kind, "n": len(renders)})

    bus = EventBus(replay_size=10, render=render)
    async with bus.subscribe() as live, bus.subscribe() as other:
        first = bus.publish("ride", FakeRide("ride-1", "amr-1"))
        bus.publish("elevator", "car A")
        got = [await live.next(), await live.next(), await other.next()]
    assert len(renders) == 2  # once per event, whatever the number of readers
    assert got[0].data == FakeRide("ride-1", "amr-1") and got[0].json == first.json
    async with bus.subscribe(last_id=bus.epoch - 1) as replayed:
        kept = replayed.replay
    assert [e.id for e in kept] == [first.id, first.id + 1]
    assert kept[0].data == Rendered(json.dumps({"kind": "ride", "n": 1}), "amr-1")
    assert kept[1].data == Rendered(json.dumps({"kind": "elevator", "n": 2}), None)
    assert len(renders) == 2
