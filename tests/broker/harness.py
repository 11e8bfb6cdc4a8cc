"""A real broker for API tests: uvicorn on a free loopback port, a migrated database, and the
emulated elevators of the site on their own free ports (real TCP all the way).

`running_broker(speedup=s)` runs the broker on one `Clock(speedup=s)`: the dispatcher's time,
its leases and door holds (control seconds: a lease of 30 s lasts 30 / s real seconds) all
advance `s` control seconds per real second, like an emulator started with the same speedup.
Tests that play the robot use `Broker.clock` to wait and to heartbeat in control time."""

from __future__ import annotations

import asyncio
import socket
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any

import httpx
import uvicorn
from fastapi import FastAPI

from broker.app import Server, create_app
from broker.auth.service import create_credential, create_robot_credential
from broker.config import (
    DatabaseSettings,
    LeaseSettings,
    LiveSettings,
    MqttBridgeSettings,
    Settings,
    ZenohSettings,
)
from broker.db import create_engine, create_sessionmaker, upgrade_database
from elevator_adapters.base import AdapterOptions
from elevator_adapters.emulator.runner import Emulator
from elevator_adapters.factory import open_adapter
from fleet_tasks import Clock
from site_model import Site

FAST_ADAPTER = AdapterOptions(
    connect_timeout_s=1.0, command_timeout_s=1.0, unavailable_after_s=1.0, backoff_max_s=0.5
)


def free_port() -> int:
    """A TCP port on the loopback that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def port_open(port: int) -> bool:
    """Something accepts TCP connections on this loopback port."""
    try:
        _, writer = await asyncio.open_connection("127.0.0.1", port)
    except OSError:
        return False
    writer.close()
    await writer.wait_closed()
    return True


def zenoh_on_free_port() -> ZenohSettings:
    """The robot API as an embedded peer on a free loopback port (multicast scouting off)."""
    return ZenohSettings(listen=[f"tcp/127.0.0.1:{free_port()}"])


@dataclass
class Broker:
    url: str
    app: FastAPI
    database_url: str
    site: Site
    clock: Clock
    zenoh_endpoint: str | None = None  # where robots connect to the robot API, if it runs

    def client(self, token: str | None = None) -> httpx.AsyncClient:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.AsyncClient(base_url=self.url, headers=headers, timeout=10.0)


async def make_token(database_url: str, *, role: str = "admin", robot: str | None = None) -> str:
    engine = create_engine(database_url)
    try:
        async with create_sessionmaker(engine)() as session:
            if robot is not None:
                _, token = await create_robot_credential(session, robot_id=robot)
            else:
                _, token = await create_credential(
                    session, kind="operator", subject=f"{role}-user", role=role
                )
            await session.commit()
        return token
    finally:
        await engine.dispose()


@asynccontextmanager
async def running_broker(
    database_url: str,
    site: Site,
    *,
    lease_ttl_s: float = 30.0,
    migrate: bool = True,
    speedup: float = 1.0,
    live: LiveSettings | None = None,
    clock: Clock | None = None,
    zenoh: ZenohSettings | None = None,
    zenoh_session: Any = None,
    mqtt_bridge: MqttBridgeSettings | None = None,
    port: int = 0,
) -> AsyncIterator[Broker]:
    """The broker; its robot API on zenoh only with `zenoh` (e.g. `zenoh_on_free_port()`),
    so that tests never collide on zenoh's default port. On a free port, or on `port` (a
    restarted broker where its clients look for it)."""
    if migrate:
        await upgrade_database(database_url)
    settings = Settings(
        database=DatabaseSettings(url=database_url),
        leases=LeaseSettings(ttl_s=lease_ttl_s),
        live=live or LiveSettings(),
        zenoh=zenoh or ZenohSettings(enabled=False),
        mqtt_bridge=mqtt_bridge or MqttBridgeSettings(),
    )
    clock = clock or Clock(speedup=speedup)
    app = create_app(
        settings,
        site,
        adapter_factory=lambda spec: open_adapter(spec, options=FAST_ADAPTER),
        clock=clock,
        zenoh_session=zenoh_session,
    )
    server = Server(
        uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on")
    )
    task = asyncio.create_task(server.serve(), name="uvicorn")
    while not server.started:
        if task.done():
            task.result()
        await asyncio.sleep(0.01)
    port = server.servers[0].sockets[0].getsockname()[1]
    try:
        endpoint = settings.zenoh.listen[0] if settings.zenoh.enabled else None
        yield Broker(f"http://127.0.0.1:{port}", app, database_url, site, clock, endpoint)
    finally:
        server.should_exit = True
        await task


@asynccontextmanager
async def emulated_site(site: Site, **options) -> AsyncIterator[tuple[Emulator, Site]]:
    async with Emulator(site, bind_port_override=0, **options) as emulator:
        yield emulator, emulator.bound_site()


async def wait_for(predicate, *, within_s: float = 10.0, every: float = 0.05):
    """Poll an async predicate until it returns something truthy; fail after `within_s`."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + within_s
    while True:
        value = await predicate()
        if value:
            return value
        if loop.time() > deadline:
            raise AssertionError(f"condition not met within {within_s} s (last: {value!r})")
        await asyncio.sleep(every)


class TcpProxy:
    """A loopback TCP proxy to `target_port` that a test can cut, to partition a process from
    a server: `cut()` closes every connection and leaves new ones hanging, accepted and never
    forwarded (a black hole: the client waits for its own timeouts); `freeze()` keeps every
    connection open but forwards nothing more (a silent partition: only the peers' own
    keepalives can tell); `heal()` forwards again. `connections` counts those forwarded."""

    def __init__(self, target_port: int) -> None:
        self.target_port = target_port
        self.port = 0
        self.cut_off = False
        self.connections = 0
        self._flowing = asyncio.Event()
        self._flowing.set()
        self._server: asyncio.Server | None = None
        self._writers: set[asyncio.StreamWriter] = set()
        self._tasks: set[asyncio.Task[None]] = set()

    async def __aenter__(self) -> TcpProxy:
        self._server = await asyncio.start_server(self._client, "127.0.0.1", 0)
        self.port = self._server.sockets[0].getsockname()[1]
        return self

    async def __aexit__(self, *exc: object) -> None:
        assert self._server is not None
        self._server.close()
        self._close_all()
        for task in list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        await self._server.wait_closed()

    def cut(self) -> None:
        self.cut_off = True
        self._close_all()

    def freeze(self) -> None:
        self.cut_off = True
        self._flowing.clear()

    def heal(self) -> None:
        self.cut_off = False
        self._flowing.set()
        self._close_all()  # the held connections fail now, so their clients connect again

    def _close_all(self) -> None:
        for writer in list(self._writers):
            writer.transport.abort()
        self._writers.clear()

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._writers.add(writer)
        if self.cut_off:
            return  # held open, never answered, until closed
        try:
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.target_port)
        except OSError:
            writer.transport.abort()
            return
        self._writers.add(up_writer)
        self.connections += 1
        for source, sink in ((reader, up_writer), (up_reader, writer)):
            task = asyncio.create_task(self._pipe(source, sink, (writer, up_writer)))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def _pipe(
        self,
        source: asyncio.StreamReader,
        sink: asyncio.StreamWriter,
        both: tuple[asyncio.StreamWriter, asyncio.StreamWriter],
    ) -> None:
        try:
            while data := await source.read(65536):
                await self._flowing.wait()
                sink.write(data)
                await sink.drain()
        except OSError:
            pass
        finally:
            for writer in both:
                writer.transport.abort()
                self._writers.discard(writer)
