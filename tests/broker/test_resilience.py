"""What the broker keeps doing when its stores fail, and what it never claims.

- A live store (Redis) that goes away stops nothing: the cars' health still follows their
  devices, ``/readyz`` says the store is unreachable, and once it is back it holds the views.
- A ride change the database refuses for good is isolated: the others are stored, the client
  of the refused one is not told it happened, the refusal is reported.
- The event stream tells a reader that fell behind how many events it missed (``lagged``).
- Leases run on the monotonic control clock: a wall-clock step moves none.
"""

from __future__ import annotations

import asyncio
import shutil
import subprocess
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from broker.config import LiveSettings
from broker.live import RedisStore
from fleet_tasks import Clock
from site_model import load_site

from .harness import emulated_site, free_port, make_token, running_broker, wait_for

SITE = load_site(Path(__file__).resolve().parents[2] / "examples/paper-building/site.yaml")


class RedisServer:
    """A Redis server of the test's own, on a free port, that the test stops and restarts."""

    def __init__(self) -> None:
        self.port = free_port()
        self.url = f"redis://127.0.0.1:{self.port}/0"
        self._process: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        binary = shutil.which("redis-server")
        assert binary, "redis-server is not installed (./dev test installs it)"
        self._process = subprocess.Popen(
            [binary, "--port", str(self.port), "--bind", "127.0.0.1", "--save", "",
             "--appendonly", "no"],
            stdout=subprocess.DEVNULL,
        )  # fmt: skip

    def stop(self) -> None:
        if self._process is not None:
            self._process.terminate()
            self._process.wait(timeout=10)
            self._process = None


@pytest.fixture
def redis_server() -> Iterator[RedisServer]:
    server = RedisServer()
    server.start()
    try:
        yield server
    finally:
        server.stop()


async def _ready(client) -> dict | None:
    answer = await client.get("/readyz")
    return answer.json() if answer.status_code == 200 else None


async def _not_ready(client) -> dict | None:
    answer = await client.get("/readyz")
    return answer.json() if answer.status_code == 503 else None


@pytest.mark.redis
async def test_a_live_store_outage_stops_no_car_and_is_reported(
    empty_database_url, redis_server: RedisServer
) -> None:
    prefix = f"test-{uuid.uuid4().hex[:8]}"
    live = LiveSettings(redis_url=redis_server.url, redis_prefix=prefix)
    emulator_context = emulated_site(SITE)
    _, site = await emulator_context.__aenter__()
    try:
        async with running_broker(empty_database_url, site, live=live) as broker:  # noqa: SIM117
            async with broker.client(await make_token(broker.database_url)) as admin:

                async def health() -> str:
                    return (await admin.get("/api/v1/elevators/E1")).json()["health"]

                await wait_for(lambda: _connected(health))
                assert await wait_for(lambda: _ready(admin))

                redis_server.stop()  # the live store goes away
                down = await wait_for(lambda: _not_ready(admin), within_s=10)
                assert down["checks"]["live_store"].startswith("error: ")
                assert down["checks"]["database"] == "ok"

                await emulator_context.__aexit__(None, None, None)  # and then the device
                emulator_context = None

                async def unavailable() -> bool:
                    return await health() == "unavailable"

                await wait_for(unavailable, within_s=15)

                redis_server.start()  # the store comes back: ready again, with the views
                await wait_for(lambda: _ready(admin), within_s=15)
                reader = RedisStore(redis_server.url, prefix=prefix)
                try:

                    async def mirrored() -> dict | None:
                        view = await reader.car("E1")
                        return view if view and view["health"] == "unavailable" else None

                    await wait_for(mirrored, within_s=15)
                finally:
                    await reader.aclose()
    finally:
        if emulator_context is not None:
            await emulator_context.__aexit__(None, None, None)


async def _connected(health) -> bool:
    return await health() == "connected"


async def test_a_stalled_event_reader_is_told_how_many_events_it_missed(
    empty_database_url,
) -> None:
    async with running_broker(empty_database_url, SITE) as broker:
        token = await make_token(broker.database_url, role="viewer")
        async with (
            broker.client(token) as viewer,
            viewer.stream("GET", "/api/v1/events", params={"kinds": "elevator"}) as stream,
        ):
            lines = stream.aiter_lines()
            assert await anext(lines) == ": connected"
            bus = broker.app.state.bus
            view = broker.app.state.engine.car("E1")
            for _ in range(1500):  # a burst while the reader reads nothing
                bus.publish("elevator", view)
            async with asyncio.timeout(10):
                async for line in lines:
                    if line == "event: lagged":
                        assert await anext(lines) == 'data: {"dropped": 500}'
                        break


class Fake:
    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


async def test_leases_follow_the_monotonic_clock_not_wall_time_steps(empty_database_url) -> None:
    """An NTP step of the wall clock expires no lease; monotonic time passing does."""
    monotonic, wall = Fake(1000.0), Fake(1_700_000_000.0)
    clock = Clock(monotonic=monotonic, wall=wall)
    async with running_broker(empty_database_url, SITE, lease_ttl_s=10.0, clock=clock) as broker:
        token = await make_token(broker.database_url, robot="amr-1")
        async with broker.client(token) as robot:
            body = {"client_request_id": "a", "origin": "2", "destination": "0"}
            ride = (await robot.post("/api/v1/rides", json=body)).json()
            created = ride["created_at"]
            wall.t += 3600.0  # the wall clock steps an hour ahead
            await asyncio.sleep(1.0)  # the clock ticks five times meanwhile
            ride = (await robot.get(f"/api/v1/rides/{ride['id']}")).json()
            assert ride["state"] == "queued"
            assert ride["created_at"] == created  # wall time shown as when it was asked
            monotonic.t += 11.0  # ten seconds pass without a heartbeat: the lease ends

            async def expired() -> dict | None:
                answer = (await robot.get(f"/api/v1/rides/{ride['id']}")).json()
                return answer if answer["state"] == "expired" else None

            gone = await wait_for(expired, within_s=5)
            assert "lease expired" in gone["history"][-1]["cause"]


async def test_connections_the_database_dropped_cost_one_answer_then_the_broker_goes_on(
    pg_url,
) -> None:
    """Pooled connections are not tested before use (`BROKER_DATABASE__PRE_PING` off): when
    PostgreSQL drops them all (a restart, a failover), the requests that meet one are
    answered 503 with Retry-After or retried by the outbox, never a 500, nothing is lost, and
    the next ones work on new connections."""
    import asyncpg

    async with emulated_site(SITE) as (_, site), running_broker(pg_url, site) as broker:
        admin = await make_token(pg_url)
        async with broker.client(admin) as client:
            for robot in ("amr-1", "amr-2", "amr-3"):
                assert (await client.post("/api/v1/robots", json={"id": robot})).status_code == 201
            body = {"client_request_id": "a", "origin": "0", "destination": "2"}
            first = await client.post("/api/v1/rides", json={**body, "robot_id": "amr-1"})
            assert first.status_code == 201
            database = pg_url.rsplit("/", 1)[1]
            killer = await asyncpg.connect("postgresql://postgres@127.0.0.1:5432/postgres")
            try:
                dropped = await killer.fetchval(
                    "SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity "
                    "WHERE datname = $1 AND pid <> pg_backend_pid()",
                    database,
                )
            finally:
                await killer.close()
            assert dropped >= 1
            statuses = []
            for robot in ("amr-2", "amr-3"):  # a write, through the outbox
                body = {
                    "client_request_id": "b",
                    "origin": "0",
                    "destination": "2",
                    "robot_id": robot,
                }
                for _ in range(5):
                    answer = await client.post("/api/v1/rides", json=body)
                    statuses.append(answer.status_code)
                    if answer.status_code != 503:
                        break
                    assert answer.headers["Retry-After"] == "1"
                    await asyncio.sleep(0.2)
                assert answer.status_code == 201, answer.text
            assert all(s in (201, 503) for s in statuses), statuses
            assert statuses.count(503) <= 1, statuses  # the pool dropped every old connection
            reads = [(await client.get(f"/api/v1/rides/{first.json()['id']}")).status_code
                     for _ in range(3)]  # fmt: skip
            assert reads[-1] == 200 and set(reads) <= {200, 503}, reads
            rides = (await client.get("/api/v1/rides", params={"limit": 10})).json()
            assert sorted(r["robot_id"] for r in rides) == ["amr-1", "amr-2", "amr-3"]
