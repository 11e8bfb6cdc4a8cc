"""The broker's FastAPI application: `create_app` and `serve`.

The lifespan builds everything from the settings and the site (database engine, event bus,
live store, one adapter per car, the engine) and tears it down in reverse order; nothing is
built at import time.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import socket
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass, field

import uvicorn
import zenoh
from fastapi import FastAPI
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy import text
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import Response
from starlette.types import Scope

import web
from broker import errors
from broker.audit.router import router as audit_router
from broker.auth.authenticator import Authenticator
from broker.auth.router import router as me_router
from broker.bridges.mqtt import MqttBridge, Present
from broker.building.router import router as site_router
from broker.config import Settings, adapter_options, replica_problem
from broker.db import PoolOptions, create_engine, create_read_engine, create_sessionmaker
from broker.elevators.router import router as elevators_router
from broker.engine import Engine
from broker.events import EventBus
from broker.live import LiveStore, MemoryStore, RedisStore
from broker.outbox import Fence
from broker.replicas.forward import Forward
from broker.replicas.process import replica_process
from broker.replicas.replica import Replica
from broker.replicas.router import router as replica_router
from broker.rides.router import router as rides_router
from broker.rides.service import active_rides, ended_since, to_datetime
from broker.robot_api.service import RobotApi
from broker.robot_api.transport import ZenohApi, open_session
from broker.robots.router import router as robots_router
from broker.stats.router import router as stats_router
from broker.stream import render
from broker.stream import router as events_router
from elevator_adapters.base import ElevatorAdapter
from elevator_adapters.factory import open_adapter
from fleet_tasks import Clock, Supervisor, TaskState
from site_model import ElevatorSpec, Site

log = logging.getLogger(__name__)

AdapterFactory = Callable[[ElevatorSpec], ElevatorAdapter]


@dataclass
class _Driving:
    """What drives the cars: the engine (its adapters) and the robot API's zenoh side."""

    engine: Engine
    robot_api: ZenohApi | None
    # what takes the engine's events out (the MQTT bridge): stopped last, so that the cars
    # stop at once even when Mosquitto is out of reach (its "offline" may wait 2 s)
    followers: Supervisor = field(default_factory=Supervisor)

    async def stop(self, *, flush: bool = True) -> None:
        """Gracefully (`flush`): no new zenoh query, the engine stops and stores what is
        pending. Stepping down: the engine (the cars) first, at once, nothing flushed."""
        if flush and self.robot_api is not None:
            await self.robot_api.stop_serving()
        if self.engine.started or not flush:
            await self.engine.stop(flush=flush)
        if self.robot_api is not None:
            await self.robot_api.aclose()
        await self.followers.aclose()


def create_app(
    settings: Settings,
    site: Site,
    *,
    adapter_factory: AdapterFactory | None = None,
    store: LiveStore | None = None,
    clock: Clock | None = None,
    zenoh_session: zenoh.Session | None = None,
    freeze_gc: bool = False,
) -> FastAPI:
    """The broker's app. `clock` is the control clock (`Clock(speedup=...)` for runs against
    an emulator running faster than real time). The robot API is served on `zenoh_session`
    (the caller's, left open), else on a session of the app's own when
    ``settings.zenoh.enabled``."""
    options = adapter_options(settings)
    factory = adapter_factory or (lambda spec: open_adapter(spec, options=options))

    async def drive(bus: EventBus, fence: Fence | None = None) -> _Driving:
        """The engine on the database (a restart's or a takeover's rides restored), one
        adapter per car, the robot API's queryables on zenoh: started, or nothing left."""
        adapters = {spec.id: factory(spec) for spec in site.elevators}
        engine = Engine(
            site=site,
            settings=settings,
            sessionmaker=app.state.sessionmaker,
            readers=app.state.readers,
            bus=bus,
            store=app.state.store,
            adapters=adapters,
            clock=clock or Clock(),
            fence=fence,
        )
        driving = _Driving(engine, None)
        session = app.state.zenoh_session
        try:
            if session is not None:
                api = RobotApi(
                    site_name=site.name,
                    engine=engine,
                    bus=bus,
                    authenticator=app.state.authenticator,
                    readers=app.state.readers,
                    writer=app.state.sessionmaker,
                    max_payload_bytes=settings.zenoh.max_payload_bytes,
                )
                driving.robot_api = ZenohApi(session, api, bus, list(adapters))
                await driving.robot_api.start()
            await engine.start()
            if settings.mqtt_bridge.url is not None:  # the arbiter's, with replicas
                readers = app.state.readers

                async def bridge_state(since: float) -> Present:
                    async with readers() as session:  # stored before their events go out
                        rides = await active_rides(session)
                        ended = await ended_since(session, to_datetime(since))
                    return Present(engine.cars(), rides, ended)

                bridge = MqttBridge(
                    settings.mqtt_bridge, site=site.name, bus=bus, state=bridge_state
                )
                driving.followers.spawn("mqtt-bridge", bridge.run)
            if driving.robot_api is not None:
                driving.robot_api.serve()
        except BaseException:
            await driving.stop(flush=False)
            raise
        return driving

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        database = settings.database
        problem = replica_problem(settings)
        if problem is not None:
            raise RuntimeError(problem)
        pools = PoolOptions(
            echo=database.echo,
            pool_size=database.pool_size,
            max_overflow=database.max_overflow,
            pool_timeout_s=database.pool_timeout_s,
            pre_ping=database.pre_ping,
        )
        db = create_engine(database.url, **pools)
        sessionmaker = create_sessionmaker(db)
        read_db = create_read_engine(database.url, **pools)
        readers = create_sessionmaker(read_db) if read_db is not None else sessionmaker
        live = store or (
            RedisStore(settings.live.redis_url, prefix=settings.live.redis_prefix)
            if settings.live.redis_url
            else MemoryStore()
        )
        authenticator = Authenticator(readers, writer=sessionmaker)
        app.state.settings = settings
        app.state.sessionmaker = sessionmaker
        app.state.readers = readers
        app.state.authenticator = authenticator
        app.state.store = live
        app.state.site = site
        app.state.replica = app.state.driving = None
        own_session = zenoh_session is None and settings.zenoh.enabled
        session = open_session(settings.zenoh) if own_session else zenoh_session
        app.state.zenoh_session = session
        try:
            if settings.replica.enabled:
                async with replica_process(app, settings, db, drive):
                    _started(freeze_gc)
                    yield
            else:
                events = settings.events
                bus = EventBus(
                    queue_size=events.queue_size, replay_size=events.replay_size, render=render
                )
                app.state.bus = app.state.readers_bus = bus
                driving = await drive(bus)
                app.state.engine, app.state.driving = driving.engine, driving
                driving.engine.supervisor.spawn("token-usage", authenticator.run)
                _started(freeze_gc)
                try:
                    yield
                finally:
                    await driving.stop()
        finally:
            if own_session and session is not None:
                session.close()
            await authenticator.flush()
            await live.aclose()
            await db.dispose()
            if read_db is not None:
                await read_db.dispose()

    app = FastAPI(
        title="Fleet elevator broker",
        version="0.1.0",
        description="Lets a fleet of robots share a building's elevators. See docs/api.md.",
        lifespan=lifespan,
    )
    if settings.replica.enabled:  # inside the body limit (added later, so outside this)
        app.add_middleware(
            Forward,
            replica=lambda: app.state.replica,
            client=lambda: app.state.forwarder,
        )
    errors.install(app)
    # each router straight onto the app: FastAPI matches a request level by level, so a
    # router of routers would cost every request a second pass
    routers = [rides_router, elevators_router, robots_router, events_router, audit_router]
    routers += [me_router, site_router, stats_router]
    if settings.replica.enabled:
        routers.append(replica_router)
    for router in routers:
        app.include_router(router, prefix="/api/v1")
    # the operators' dashboard (docs/dashboard.md): the page at `/`, its files under /assets
    app.mount("/assets", _Assets(directory=web.ROOT), name="assets")

    @app.get("/", include_in_schema=False)
    async def dashboard() -> FileResponse:
        return FileResponse(web.ROOT / "index.html", headers={"Cache-Control": "no-cache"})

    @app.get("/healthz", tags=["health"])
    async def healthz() -> dict[str, str]:
        """The process is up."""
        return {"status": "ok"}

    @app.get("/readyz", tags=["health"])
    async def readyz() -> JSONResponse:
        """The broker can serve: its database and live store answer, its engine and every
        background task run, and no ride change waits for the database."""
        return JSONResponse(*await _readiness(app))

    return app


def _started(freeze_gc: bool) -> None:
    if freeze_gc:
        # what is built by now lives as long as the process: out of the cyclic collector's
        # sight (gc.freeze), its full collections scan only what came later
        gc.collect()
        gc.freeze()
        # the youngest generation is collected once 20,000 objects more were made than freed
        # (Python's default is 700): fifty requests in flight hold a few hundred objects each,
        # so the count crossed 700 about 160 times a thousand ride requests, with a collection
        # of the middle generation every tenth time; that was about a tenth of the loop's CPU
        # (`bench/api_load.py`). The garbage a collection would find waits a little longer
        gc.set_threshold(20_000, 10, 10)


# reported in /readyz without making the broker unready: rides go on without them
_ADVISORY = frozenset({"outbox_refused", "task:mqtt-bridge"})


async def _readiness(app: FastAPI) -> tuple[dict[str, object], int]:
    async def database() -> None:
        async with app.state.sessionmaker() as session:
            await session.execute(text("SELECT 1"))

    replica: Replica | None = app.state.replica
    engine: Engine | None = app.state.engine
    driving: _Driving | None = app.state.driving
    probes = {"database": database, "live_store": app.state.store.ping}
    if replica is not None:
        probes["event_stream"] = app.state.stream.ping
    checks: dict[str, str] = {}
    for name, probe in probes.items():
        try:
            async with asyncio.timeout(2.0):
                await probe()
            checks[name] = "ok"
        except Exception as exc:
            checks[name] = f"error: {type(exc).__name__}: {exc}"
    tasks = dict(app.state.tasks.status()) if replica is not None else {}
    if replica is not None:
        # a standby serves by forwarding: it needs an arbiter to forward to
        if not replica.is_arbiter and replica.arbiter_url is None:
            checks["replica"] = "standby: no arbiter known"
        else:
            checks["replica"] = "ok"
    if engine is not None:
        checks["engine"] = "ok" if engine.started else "not started"
        tasks |= engine.supervisor.status()
    elif replica is None:
        checks["engine"] = "not started"
    if driving is not None:
        tasks |= driving.followers.status()
    for name, status in tasks.items():
        if status.state is not TaskState.running:
            checks[f"task:{name}"] = f"{status.state}: {status.last_error or 'ended'}"
    outbox = engine.outbox if engine is not None else None
    if outbox is not None and outbox.last_error is not None:
        checks["outbox"] = f"{outbox.pending} rides not stored: {outbox.last_error}"
    if outbox is not None and outbox.failed:
        checks["outbox_refused"] = f"{len(outbox.failed)} rides refused by the database"
    ready = all(v == "ok" for k, v in checks.items() if k not in _ADVISORY)
    body: dict[str, object] = {"status": "ready" if ready else "not ready", "checks": checks}
    if replica is not None:
        body["replica"] = replica.status()
    return body, 200 if ready else 503


class _Assets(StaticFiles):
    """The dashboard's files: its scripts, styles and pictures only (not the package's
    Python, nor what else the folder holds)."""

    async def get_response(self, path: str, scope: Scope) -> Response:
        if not path.endswith((".js", ".css", ".png", ".svg")):
            raise StarletteHTTPException(404)
        return await super().get_response(path, scope)


class Server(uvicorn.Server):
    """uvicorn, closing the app's event bus when it shuts down: the event streams end (their
    readers reconnect to the next broker) instead of holding the shutdown up forever, as an
    open stream does, e.g. a dashboard's."""

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        state = getattr(self.config.app, "state", None)
        for name in ("readers_bus", "bus"):  # (a replica's streams read the first)
            bus: EventBus | None = getattr(state, name, None)
            if bus is not None:
                bus.close()
        await super().shutdown(sockets)


def serve(settings: Settings, site: Site, *, host: str, port: int, emulate: bool = False) -> None:
    """Run the broker with uvicorn until interrupted; with `emulate`, the site's elevators
    run emulated in the same process (with `settings.emulator`), their ground truth on the
    broker's zenoh session."""
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    # opened here, before anything starts, so that a taken port stops `serve` with one line
    # (`ZenohUnavailable`); the emulated cars publish their ground truth on it too
    session = open_session(settings.zenoh) if settings.zenoh.enabled else None
    app = create_app(settings, site, zenoh_session=session, freeze_gc=True)
    # asyncio's own loop, the one the tests run on (the emulator's device server and the event
    # stream's buffer limits are not what uvloop's transports expect); httptools parses HTTP
    config = uvicorn.Config(
        app, host=host, port=port, log_level="info", loop="asyncio",
        access_log=settings.access_log,
    )  # fmt: skip
    server = Server(config)

    async def main() -> None:
        from elevator_adapters.emulator.runner import Emulator

        options = settings.emulator
        async with Emulator(
            site, seed=options.seed, people_rate=options.people_rate, zenoh_session=session
        ):
            await server.serve()

    try:
        if emulate:
            asyncio.run(main())
        else:
            server.run()
    finally:
        if session is not None:
            session.close()
