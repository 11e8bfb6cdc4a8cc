"""Several broker replicas: the lease (real PostgreSQL), and real `serve` processes that are
killed (SIGKILL) or cut from PostgreSQL in the middle of a ride.

The emulated car and its button device run in the test over real TCP: the test plays the
robot with the car as its eyes, and records which device connection (session) sent each
command (the device's log), to check that no two replicas ever drove the car at once: once a
later session has sent a command, no earlier one sends again.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import signal
import sys
import time
import uuid
from collections.abc import AsyncIterator
from pathlib import Path

import httpx
import pytest
import yaml
from sqlalchemy import text
from sqlalchemy.ext.asyncio import AsyncSession

from broker.config import ReplicaSettings
from broker.db import create_engine, upgrade_database
from broker.outbox import Fenced
from broker.replicas.lease import Lease
from broker.replicas.replica import Replica
from site_model import load_site

from .harness import TcpProxy, emulated_site, free_port, make_token, wait_for

pytestmark = [pytest.mark.postgres, pytest.mark.redis]

SITE = load_site(Path(__file__).resolve().parents[2] / "examples/paper-building/site.yaml")
REDIS_URL = "redis://127.0.0.1:6379/0"
PG_PORT = 5432


@pytest.fixture
async def migrated(pg_url: str) -> str:
    await upgrade_database(pg_url)
    return pg_url


# ---------------------------------------------------------------- the lease, on PostgreSQL


async def test_one_holder_at_a_time_each_term_a_new_epoch(migrated: str) -> None:
    engine = create_engine(migrated)
    try:
        a = Lease(engine, name="site", me="a", url="http://a", ttl_s=0.5)
        b = Lease(engine, name="site", me="b", url="http://b", ttl_s=0.5)
        assert await a.acquire() == 1
        assert await b.acquire() is None  # a holds it
        assert await a.renew(1)
        assert not await b.renew(1)  # not b's
        holder = await b.current()
        assert holder is not None and (holder.holder, holder.url, holder.live) == (
            "a",
            "http://a",
            True,
        )
        await wait_for(lambda: _lapsed(b), within_s=5)
        assert await b.acquire() == 2
        assert not await a.renew(1)  # a's term is over
        assert await a.acquire() is None
        await b.release(2)
        assert await a.acquire() == 3  # released: taken at once
    finally:
        await engine.dispose()


async def _lapsed(lease: Lease) -> bool:
    holder = await lease.current()
    return holder is not None and not holder.live


async def test_a_term_that_is_over_cannot_write_and_a_writing_term_delays_its_successor(
    migrated: str,
) -> None:
    engine = create_engine(migrated)
    try:
        a = Lease(engine, name="site", me="a", url="http://a", ttl_s=1.0)
        b = Lease(engine, name="site", me="b", url="http://b", ttl_s=1.0)
        assert await a.acquire() == 1
        async with engine.connect() as connection, AsyncSession(bind=connection) as session:
            await a.fence(1)(session)  # term 1 holds: its lock is held, shared
            await wait_for(lambda: _expired_by_clock(engine), within_s=5)
            takeover = asyncio.create_task(b.acquire())
            await asyncio.sleep(0.3)
            assert not takeover.done()  # waits for term 1's transaction
            await session.commit()
        assert await takeover == 2
        async with AsyncSession(bind=engine) as session:
            with pytest.raises(Fenced):
                await a.fence(1)(session)
    finally:
        await engine.dispose()


async def test_writes_of_a_live_term_wait_for_no_standby_and_for_each_other(migrated: str) -> None:
    engine = create_engine(migrated)
    try:
        a = Lease(engine, name="site", me="a", url="http://a", ttl_s=30.0)
        b = Lease(engine, name="site", me="b", url="http://b", ttl_s=30.0)
        assert await a.acquire() == 1
        async with contextlib.AsyncExitStack() as stack:
            for _ in range(2):  # two of term 1's writes in flight at once
                connection = await stack.enter_async_context(engine.connect())
                session = await stack.enter_async_context(AsyncSession(bind=connection))
                await a.fence(1)(session)
            # a standby trying every renew_s neither waits for them nor holds them up
            assert await asyncio.wait_for(b.acquire(), 1.0) is None
            assert await asyncio.wait_for(a.renew(1), 1.0)
            row = await connection.execute(text("SELECT xmax::text FROM replica_leases"))
            assert row.scalar_one() == "0"  # the row is not locked by the writes
    finally:
        await engine.dispose()


async def _expired_by_clock(engine) -> bool:
    async with engine.connect() as connection:
        row = await connection.execute(
            text("SELECT expires_at < clock_timestamp() FROM replica_leases")
        )
        return bool(row.scalar_one())


def test_replicas_refuse_sqlite() -> None:
    from broker.config import DatabaseSettings, LiveSettings, Settings, replica_problem

    settings = Settings(
        database=DatabaseSettings(url="sqlite+aiosqlite:///x.db"),
        live=LiveSettings(redis_url=REDIS_URL),
        replica=ReplicaSettings(enabled=True, id="a", advertise_url="http://a"),
    )
    assert "PostgreSQL" in (replica_problem(settings) or "")


# ---------------------------------------------------------------- two `Replica`s, fake terms


class _Log:
    """Terms begun and ended, in order, by replica."""

    def __init__(self) -> None:
        self.entries: list[tuple[str, str, int]] = []
        self.driving: set[str] = set()
        self.overlaps = 0

    def term(self, me: str):
        log = self

        class Term:
            def __init__(self, epoch: int) -> None:
                self.epoch = epoch

            async def stop(self) -> None:
                log.driving.discard(me)
                log.entries.append((me, "stop", self.epoch))

        async def start(epoch: int) -> Term:
            if log.driving - {me}:
                log.overlaps += 1
            log.driving.add(me)
            log.entries.append((me, "start", epoch))
            return Term(epoch)

        return start


@contextlib.asynccontextmanager
async def _replica(url: str, me: str, log: _Log) -> AsyncIterator[Replica]:
    engine = create_engine(url)
    settings = ReplicaSettings(
        enabled=True, id=me, advertise_url=f"http://{me}", lease_ttl_s=2.0, renew_s=0.25
    )
    lease = Lease(engine, name="site", me=me, url=f"http://{me}", ttl_s=settings.lease_ttl_s)
    replica = Replica(lease=lease, settings=settings, start_term=log.term(me))
    task = asyncio.create_task(replica.run())
    try:
        yield replica
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        await engine.dispose()


async def _true(value):
    return value


async def test_a_replica_cut_from_the_database_steps_down_before_another_takes_over(
    migrated: str,
) -> None:
    log = _Log()
    async with TcpProxy(PG_PORT) as proxy:
        cut_url = migrated.replace(f":{PG_PORT}/", f":{proxy.port}/")
        async with _replica(cut_url, "a", log) as a:
            await wait_for(lambda: _true(a.is_arbiter))
            async with _replica(migrated, "b", log) as b:
                await wait_for(lambda: _true(b.arbiter_url == "http://a"))
                proxy.cut()
                began = time.monotonic()
                await wait_for(lambda: _true(not a.is_arbiter), within_s=5)
                stepped_down = time.monotonic() - began
                await wait_for(lambda: _true(b.is_arbiter), within_s=10)
                taken_over = time.monotonic() - began
                print(f"cut: a stepped down after {stepped_down:.2f} s, b took over after "
                      f"{taken_over:.2f} s (ttl 2 s, renew 0.25 s)")  # fmt: skip
                proxy.heal()
                await wait_for(lambda: _true(a.arbiter_url == "http://b"), within_s=10)
                assert not a.is_arbiter
    assert log.overlaps == 0
    assert log.entries == [("a", "start", 1), ("a", "stop", 1), ("b", "start", 2), ("b", "stop", 2)]


async def test_a_replica_that_stops_releases_its_lease_to_the_next(migrated: str) -> None:
    log = _Log()
    async with contextlib.AsyncExitStack() as a_running:
        a = await a_running.enter_async_context(_replica(migrated, "a", log))
        await wait_for(lambda: _true(a.is_arbiter))
        async with _replica(migrated, "b", log) as b:
            await wait_for(lambda: _true(b.arbiter_url == "http://a"))
            await a_running.aclose()
            engine = create_engine(migrated)
            try:  # released: lapsed at once, or b's already; b need not wait out a's TTL
                holder = await Lease(engine, name="site", me="x", url="", ttl_s=1).current()
            finally:
                await engine.dispose()
            assert holder is not None and (not holder.live or holder.holder == "b")
            await wait_for(lambda: _true(b.is_arbiter))
    assert log.overlaps == 0
    assert log.entries == [("a", "start", 1), ("a", "stop", 1), ("b", "start", 2), ("b", "stop", 2)]


# ---------------------------------------------------------------- real `serve` processes


class Process:
    """One `elevator-broker serve` replica."""

    def __init__(
        self,
        name: str,
        database_url: str,
        site_file: Path,
        prefix: str,
        *,
        zenoh: bool = False,
        env: dict[str, str] | None = None,
    ) -> None:
        self.name, self.port, self.env = name, free_port(), env or {}
        self.zenoh = f"tcp/127.0.0.1:{free_port()}" if zenoh else None
        self.url = f"http://127.0.0.1:{self.port}"
        self.database_url, self.site_file, self.prefix = database_url, site_file, prefix
        self.process: asyncio.subprocess.Process | None = None

    async def start(self, log_dir: Path) -> None:
        env = {
            **os.environ,
            "BROKER_LEASES__TTL_S": "300",  # the robot's lease: no heartbeats needed here
            "BROKER_ZENOH__ENABLED": "true" if self.zenoh else "false",
            "BROKER_ZENOH__LISTEN": json.dumps([self.zenoh] if self.zenoh else []),
            "BROKER_LIVE__REDIS_URL": REDIS_URL,
            "BROKER_LIVE__REDIS_PREFIX": self.prefix,
            "BROKER_REPLICA__ENABLED": "true",
            "BROKER_REPLICA__ID": self.name,
            "BROKER_REPLICA__ADVERTISE_URL": self.url,
            "BROKER_REPLICA__LEASE_TTL_S": str(TTL_S),
            "BROKER_REPLICA__RENEW_S": str(RENEW_S),
            "BROKER_ADAPTERS__CONNECT_TIMEOUT_S": "1",
            "BROKER_ADAPTERS__BACKOFF_MAX_S": "0.5",
            **self.env,
        }
        output = (log_dir / f"{self.name}.log").open("ab")
        self.process = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "broker.cli", "serve", "--site", str(self.site_file),
            "--database-url", self.database_url, "--port", str(self.port),
            env=env, stdout=output, stderr=output,
        )  # fmt: skip
        output.close()
        await wait_for(self.status, within_s=30)

    async def status(self) -> dict | None:
        """The replica's part of /readyz (None: not answering)."""
        try:
            async with httpx.AsyncClient(timeout=5) as client:
                answer = await client.get(f"{self.url}/readyz")
        except httpx.TransportError:
            return None
        return answer.json().get("replica")

    async def role(self) -> str | None:
        status = await self.status()
        return None if status is None else status["role"]

    def kill(self) -> None:
        assert self.process is not None
        self.process.send_signal(signal.SIGKILL)

    async def stop(self) -> None:
        if self.process is None or self.process.returncode is not None:
            return
        self.process.terminate()
        try:
            await asyncio.wait_for(self.process.wait(), 15)
        except TimeoutError:
            self.kill()
            await self.process.wait()


TTL_S, RENEW_S = 3.0, 0.5


class DeviceLog(logging.Handler):
    """(car, session, command) of every command the emulated devices accepted, in order."""

    def __init__(self) -> None:
        super().__init__()
        self.commands: list[tuple[str, int, str]] = []

    def emit(self, record: logging.LogRecord) -> None:
        car, session, command = record.args  # "device %s: session %d: %s"
        self.commands.append((car, session, command))

    def violations(self) -> list[str]:
        """Commands sent by a connection after a later connection to the same car had sent."""
        latest: dict[str, int] = {}
        found = []
        for car, session, command in self.commands:
            if session < latest.get(car, 0):
                found.append(f"{car}: session {session} sent {command} after {latest[car]}")
            latest[car] = max(latest.get(car, 0), session)
        return found


@contextlib.asynccontextmanager
async def _device_log() -> AsyncIterator[DeviceLog]:
    handler = DeviceLog()
    logger = logging.getLogger("elevator_adapters.emulator.device")
    level = logger.level
    logger.setLevel(logging.INFO)
    logger.addHandler(handler)
    try:
        yield handler
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)


async def _retrying(client: httpx.AsyncClient, method: str, url: str, **kw) -> httpx.Response:
    """A robot's call: re-sent while the broker answers 503 (no arbiter, during a takeover)."""
    for _ in range(200):
        try:
            answer = await client.request(method, url, **kw)
        except httpx.TransportError:
            await asyncio.sleep(0.1)
            continue
        if answer.status_code != 503:
            return answer
        await asyncio.sleep(float(answer.headers.get("Retry-After", "1")) / 4)
    raise AssertionError(f"{method} {url}: still 503 after 200 tries")


async def _read_events(
    url: str, token: str, into: list[dict], *, last_event_id: int | None = None
) -> None:
    """The ride events of the SSE stream at `url`, appended to `into` (until cancelled)."""
    headers = {"Authorization": f"Bearer {token}"}
    if last_event_id is not None:
        headers["Last-Event-ID"] = str(last_event_id)
    stream = f"{url}/api/v1/events?kinds=ride"
    async with (
        httpx.AsyncClient(timeout=None) as client,
        client.stream("GET", stream, headers=headers) as answer,
    ):
        event: dict = {}
        async for line in answer.aiter_lines():
            if line.startswith("id: "):
                event["id"] = int(line[4:])
            elif line.startswith("event: "):
                event["kind"] = line[7:]
            elif line.startswith("data: "):
                event["data"] = json.loads(line[6:])
            elif not line:
                if event.get("kind") == "ride":
                    into.append(event)
                event = {}


class Scene:
    """Two replicas on one database and one Redis, the site's cars emulated in the test."""

    def __init__(self, emulator, a: Process, b: Process, admin: str, robot: str) -> None:
        self.emulator, self.a, self.b = emulator, a, b
        self.admin, self.robot = admin, robot

    def car(self):
        return self.emulator.cars["E1"].car

    def robot_client(self) -> httpx.AsyncClient:
        """The robot's REST client, on the standby (b)."""
        headers = {"Authorization": f"Bearer {self.robot}"}
        return httpx.AsyncClient(base_url=self.b.url, headers=headers, timeout=15)

    async def door_open_at(self, floor: str) -> bool:
        car = self.car()
        return car.level_floor == floor and car.door_fraction > 0.3


@contextlib.asynccontextmanager
async def _scene(
    pg_url: str,
    tmp_path: Path,
    *,
    a_database_url: str | None = None,
    zenoh: bool = False,
    env: dict[str, dict[str, str]] | None = None,
):
    """Replicas a (the arbiter) and b (the standby); `env`: settings of each, by name."""
    await upgrade_database(pg_url)
    admin = await make_token(pg_url)
    robot = await make_token(pg_url, robot="amr-1")
    prefix = f"replica-test-{uuid.uuid4().hex[:8]}"
    async with emulated_site(SITE) as (emulator, site):
        site_file = tmp_path / "site.yaml"
        site_file.write_text(yaml.safe_dump(site.model_dump(mode="json", exclude={"base_dir"})))
        env = env or {}
        a = Process("a", a_database_url or pg_url, site_file, prefix, zenoh=zenoh, env=env.get("a"))
        b = Process("b", pg_url, site_file, prefix, zenoh=zenoh, env=env.get("b"))
        try:
            await a.start(tmp_path)
            await wait_for(lambda: _is(a.role(), "arbiter"), within_s=30)
            await b.start(tmp_path)
            await wait_for(lambda: _is(b.role(), "standby"), within_s=30)
            yield Scene(emulator, a, b, admin, robot)
        finally:
            await a.stop()
            await b.stop()
            import redis.asyncio as redis

            client = redis.from_url(REDIS_URL)
            await client.delete(f"{prefix}:events", f"{prefix}:cars")
            await client.aclose()


async def _arbiter_seen_by(replica: Process, arbiter: str) -> bool:
    status = await replica.status()
    return status is not None and (status["arbiter"] or {}).get("id") == arbiter


async def _is(value, expected) -> bool:
    return (await value) == expected


async def _board(scene: Scene, robot: httpx.AsyncClient) -> dict:
    """A ride 0 -> 2 through the standby, the door held for the robot: `boarding`."""
    body = {"client_request_id": "r-1", "origin": "0", "destination": "2", "at_hall": True}
    answer = await _retrying(robot, "POST", "/api/v1/rides", json=body)
    assert answer.status_code == 201, answer.text
    ride = answer.json()
    await wait_for(lambda: scene.door_open_at("0"), within_s=60)
    seen = {"observation": "door_opening"}
    answer = await _retrying(robot, "POST", f"/api/v1/rides/{ride['id']}/observations", json=seen)
    assert answer.json()["state"] == "boarding", answer.text
    await wait_for(lambda: _true(scene.emulator.cars["E1"].device.held))
    return ride


async def _ride_on(scene: Scene, robot: httpx.AsyncClient, ride: dict) -> dict:
    """The rest of the ride, once the door is held for the robot: in, up, out at floor 2."""
    await wait_for(lambda: _true(scene.emulator.cars["E1"].device.held), within_s=30)
    entered = {"progress": "entered"}
    answer = await _retrying(robot, "POST", f"/api/v1/rides/{ride['id']}/progress", json=entered)
    assert answer.json()["state"] == "riding", answer.text
    url = f"/api/v1/rides/{ride['id']}"
    for _ in range(10):  # a car the broker cannot yet verify: told to stay, it probes
        await wait_for(lambda: scene.door_open_at("2"), within_s=60)
        seen = {"observation": "door_opening"}
        answer = await _retrying(robot, "POST", f"{url}/observations", json=seen)
        if answer.json()["instruction"] == "exit":
            break
        assert answer.json()["instruction"] == "stay_in_car", answer.text
        await wait_for(lambda: _true(scene.car().door_fraction < 0.05), within_s=60)
        seen = {"observation": "door_closed"}
        answer = await _retrying(robot, "POST", f"{url}/observations", json=seen)
    assert answer.json()["instruction"] == "exit", answer.text
    answer = await _retrying(robot, "POST", f"{url}/progress", json={"progress": "exited"})
    assert answer.json()["state"] == "completed", answer.text
    return answer.json()


async def _get(base: str, token: str, path: str) -> dict:
    headers = {"Authorization": f"Bearer {token}"}
    async with httpx.AsyncClient(base_url=base, headers=headers, timeout=15) as client:
        return (await _retrying(client, "GET", path)).json()


def _squeeze(states: list[str]) -> list[str]:
    """The states without repeats in a row (a change that kept the state: a door seen)."""
    return [s for i, s in enumerate(states) if i == 0 or states[i - 1] != s]


def _states(events: list[dict], ride_id: str) -> list[str]:
    return [e["data"]["state"] for e in events if e["data"]["id"] == ride_id]


@pytest.mark.slow
async def test_kill_the_arbiter_mid_ride_the_standby_takes_over_and_the_ride_completes(
    pg_url: str, tmp_path: Path
) -> None:
    async with _device_log() as device, _scene(pg_url, tmp_path) as scene:
        events: list[dict] = []
        reading = asyncio.create_task(_read_events(scene.b.url, scene.admin, events))
        try:
            async with scene.robot_client() as robot:
                ride = await _board(scene, robot)  # through the standby, forwarded
                scene.a.kill()  # the robot in the car's door, the door held by a
                killed = time.monotonic()
                await wait_for(lambda: _is(scene.b.role(), "arbiter"), within_s=30)
                print(f"\nkill -9: b is the arbiter {time.monotonic() - killed:.2f} s later "
                      f"(lease ttl {TTL_S} s, renew {RENEW_S} s)")  # fmt: skip
                done = await _ride_on(scene, robot, ride)
            await wait_for(lambda: _true("completed" in _states(events, ride["id"])))
            history = (await _get(scene.b.url, scene.admin, f"/api/v1/rides/{ride['id']}"))[
                "history"
            ]
        finally:  # an open stream would keep b from stopping
            reading.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await reading
    assert done["state"] == "completed"
    # stored once each, in order, nothing lost across the takeover ...
    assert [h["seq"] for h in history] == list(range(len(history)))
    states = [h["to_state"] for h in history]
    assert states[-1] == "completed" and "riding" in states
    # ... and the standby's stream saw every change, in order, ids increasing
    assert _squeeze(_states(events, ride["id"])) == _squeeze(states)
    ids = [e["id"] for e in events]
    assert ids == sorted(ids) and len(set(ids)) == len(ids)
    assert device.violations() == []
    sessions = {s for car, s, _ in device.commands if car == "E1"}
    assert len(sessions) >= 2  # both replicas drove E1, one after the other


@pytest.mark.slow
async def test_an_arbiter_cut_from_postgresql_steps_down_and_the_other_takes_over(
    pg_url: str, tmp_path: Path
) -> None:
    async with TcpProxy(PG_PORT) as proxy:
        cut_url = pg_url.replace(f":{PG_PORT}/", f":{proxy.port}/")
        async with (
            _device_log() as device,
            _scene(pg_url, tmp_path, a_database_url=cut_url) as scene,
            scene.robot_client() as robot,
        ):
            on_b: list[dict] = []
            on_a: list[dict] = []
            reading = asyncio.create_task(_read_events(scene.b.url, scene.admin, on_b))
            try:
                ride = await _board(scene, robot)
                proxy.cut()
                cut = time.monotonic()
                await wait_for(lambda: _is(scene.a.role(), "standby"), within_s=30)
                stepped_down = time.monotonic() - cut
                await wait_for(lambda: _is(scene.b.role(), "arbiter"), within_s=30)
                took = time.monotonic() - cut
                print(f"\ncut from PostgreSQL: a stepped down {stepped_down:.2f} s later, "
                      f"b took over {took:.2f} s later (ttl {TTL_S} s)")  # fmt: skip
                done = await _ride_on(scene, robot, ride)
                await wait_for(lambda: _true("completed" in _states(on_b, ride["id"])))
                proxy.heal()
                await wait_for(lambda: _arbiter_seen_by(scene.a, "b"), within_s=30)
                assert await scene.a.role() == "standby"
                # a's stream, from before the first event b's showed: the same events, ids
                since = on_b[0]["id"] - 1
                replaying = asyncio.create_task(
                    _read_events(scene.a.url, scene.admin, on_a, last_event_id=since)
                )
                try:
                    await wait_for(lambda: _true(len(on_a) >= len(on_b)))
                finally:
                    replaying.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await replaying
            finally:  # an open stream would keep b from stopping
                reading.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await reading
    assert on_a[: len(on_b)] == on_b
    assert done["state"] == "completed"
    assert device.violations() == []


@pytest.mark.slow
async def test_on_zenoh_only_the_arbiter_answers_and_after_a_kill_the_next_one_does(
    pg_url: str, tmp_path: Path
) -> None:
    import zenoh

    from site_model import keys

    from .test_robot_api import ask

    async with _scene(pg_url, tmp_path, zenoh=True) as scene:
        config = {  # a robot's peer, connected to both replicas
            "mode": "peer",
            "connect": {"endpoints": [scene.a.zenoh, scene.b.zenoh]},
            "scouting": {"multicast": {"enabled": False}},
        }
        session = zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
        try:
            beat = f"{keys.api_prefix(SITE.name)}/robots/amr-1/heartbeat"
            ok, answer = await ask(session, beat, b"", scene.robot)  # exactly one reply: a's
            assert ok and answer["robot_id"] == "amr-1"
            scene.a.kill()
            await wait_for(lambda: _is(scene.b.role(), "arbiter"), within_s=30)
            ok, answer = await ask(session, beat, b"", scene.robot)  # b's
            assert ok and answer["robot_id"] == "amr-1"
        finally:
            session.close()


# ---------------------------------------------------------------- forwarding, in process


class _Standby:
    """What `Forward` reads of a replica: a standby that knows `arbiter_url`."""

    def __init__(self, arbiter_url: str | None) -> None:
        self.id, self.is_arbiter, self.arbiter_url = "b", False, arbiter_url


def _forwarding(arbiter_url: str | None, arbiter: httpx.AsyncBaseTransport) -> httpx.AsyncClient:
    """A client of a standby whose requests `Forward` sends to the app behind `arbiter`."""
    from starlette.applications import Starlette
    from starlette.responses import PlainTextResponse
    from starlette.routing import Route

    from broker.replicas.forward import Forward

    async def local(_request) -> PlainTextResponse:
        return PlainTextResponse("answered locally", 299)

    standby = Starlette(routes=[Route("/{path:path}", local, methods=["GET", "POST"])])
    forwarder = httpx.AsyncClient(transport=arbiter)
    app = Forward(standby, replica=lambda: _Standby(arbiter_url), client=lambda: forwarder)
    return httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://standby")


async def _echo(request) -> object:
    from starlette.responses import JSONResponse

    body = {
        "method": request.method,
        "url": str(request.url),
        "authorization": request.headers.get("authorization"),
        "forwarded_by": request.headers.get("x-broker-forwarded-by"),
        "body": (await request.body()).decode(),
    }
    return JSONResponse(body, 201, headers={"Retry-After": "7"})


def _arbiter_app() -> httpx.ASGITransport:
    from starlette.applications import Starlette
    from starlette.routing import Route

    return httpx.ASGITransport(
        app=Starlette(routes=[Route("/{path:path}", _echo, methods=["GET", "POST"])])
    )


async def test_a_standby_forwards_the_request_as_it_came_and_the_answer_as_it_is() -> None:
    async with _forwarding("http://arbiter:8000", _arbiter_app()) as client:
        answer = await client.post(
            "/api/v1/rides?x=1", content=b'{"a": 1}', headers={"Authorization": "Bearer t"}
        )
        assert answer.status_code == 201 and answer.headers["Retry-After"] == "7"
        assert answer.json() == {
            "method": "POST",
            "url": "http://arbiter:8000/api/v1/rides?x=1",
            "authorization": "Bearer t",
            "forwarded_by": "b",
            "body": '{"a": 1}',
        }
        # the event stream, the replica's status and what is not the API: answered locally
        for path in ("/api/v1/events", "/api/v1/replica", "/readyz"):
            assert (await client.get(path)).status_code == 299


@pytest.mark.parametrize("case", ["no arbiter", "already forwarded", "arbiter down"])
async def test_a_standby_with_no_arbiter_to_reach_answers_503_no_arbiter(case: str) -> None:
    url = None if case == "no arbiter" else f"http://127.0.0.1:{free_port()}"
    transport = _arbiter_app() if case == "already forwarded" else httpx.AsyncHTTPTransport()
    headers = {"X-Broker-Forwarded-By": "a"} if case == "already forwarded" else {}
    async with _forwarding(url, transport) as client:
        answer = await client.post("/api/v1/rides", json={}, headers=headers)
    assert answer.status_code == 503
    assert answer.headers["Retry-After"] == "1"
    assert answer.json()["error"]["code"] == "no_arbiter"
