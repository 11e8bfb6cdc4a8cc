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
from collections.abc import AsyncIterator, Callable, Mapping
from contextlib import asynccontextmanager

import uvicorn
import zenoh
from fastapi import APIRouter, FastAPI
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
from broker.bridges.mqtt import MqttBridge
from broker.building.router import router as site_router
from broker.config import Settings, adapter_options
from broker.core.ride import Ride
from broker.db import create_engine, create_read_engine, create_sessionmaker
from broker.elevators.router import router as elevators_router
from broker.engine import Engine
from broker.events import EventBus
from broker.live import LiveStore, MemoryStore, RedisStore
from broker.rides.router import router as rides_router
from broker.rides.service import active_rides
from broker.robot_api.service import RobotApi
from broker.robot_api.transport import ZenohApi, open_session
from broker.robots.router import router as robots_router
from broker.snapshots import CarSnapshot
from broker.stats.router import router as stats_router
from broker.stream import router as events_router
from elevator_adapters.base import ElevatorAdapter
from elevator_adapters.factory import open_adapter
from fleet_tasks import Clock, TaskState
from site_model import ElevatorSpec, Site

log = logging.getLogger(__name__)

AdapterFactory = Callable[[ElevatorSpec], ElevatorAdapter]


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

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        database = settings.database
        db = create_engine(
            database.url,
            echo=database.echo,
            pool_size=database.pool_size,
            max_overflow=database.max_overflow,
            pool_timeout_s=database.pool_timeout_s,
        )
        sessionmaker = create_sessionmaker(db)
        read_db = create_read_engine(database.url, echo=database.echo)
        readers = create_sessionmaker(read_db) if read_db is not None else sessionmaker
        events = settings.events
        bus = EventBus(queue_size=events.queue_size, replay_size=events.replay_size)
        live = store or (
            RedisStore(settings.live.redis_url, prefix=settings.live.redis_prefix)
            if settings.live.redis_url
            else MemoryStore()
        )
        adapters: Mapping[str, ElevatorAdapter] = {
            spec.id: factory(spec) for spec in site.elevators
        }
        engine = Engine(
            site=site,
            settings=settings,
            sessionmaker=sessionmaker,
            readers=readers,
            bus=bus,
            store=live,
            adapters=adapters,
            clock=clock or Clock(),
        )
        authenticator = Authenticator(readers, writer=sessionmaker)
        app.state.sessionmaker = sessionmaker
        app.state.readers = readers
        app.state.authenticator = authenticator
        app.state.bus = bus
        app.state.store = live
        app.state.engine = engine
        app.state.site = site
        own_session = zenoh_session is None and settings.zenoh.enabled
        session = open_session(settings.zenoh) if own_session else zenoh_session
        robot_api = None
        if session is not None:
            api = RobotApi(
                site_name=site.name,
                engine=engine,
                bus=bus,
                authenticator=authenticator,
                readers=readers,
                writer=sessionmaker,
                max_payload_bytes=settings.zenoh.max_payload_bytes,
            )
            robot_api = ZenohApi(session, api, bus, list(adapters))
            await robot_api.start()
        await engine.start()
        engine.supervisor.spawn("token-usage", authenticator.run)
        if settings.mqtt_bridge.url is not None:

            async def bridge_state() -> tuple[list[CarSnapshot], list[Ride]]:
                async with readers() as session:  # stored before their events are published
                    return engine.cars(), await active_rides(session)

            bridge = MqttBridge(settings.mqtt_bridge, site=site.name, bus=bus, state=bridge_state)
            engine.supervisor.spawn("mqtt-bridge", bridge.run)
        if robot_api is not None:
            robot_api.serve()
        if freeze_gc:
            # what is built by now lives as long as the process: out of the cyclic collector's
            # sight (gc.freeze), its full collections scan only what came later
            gc.collect()
            gc.freeze()
        try:
            yield
        finally:
            if robot_api is not None:
                await robot_api.stop_serving()
            await engine.stop()
            if robot_api is not None:
                await robot_api.aclose()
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
    errors.install(app)
    api = APIRouter(prefix="/api/v1")
    for router in (
        elevators_router,
        rides_router,
        robots_router,
        events_router,
        audit_router,
        me_router,
        site_router,
        stats_router,
    ):
        api.include_router(router)
    app.include_router(api)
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


# reported in /readyz without making the broker unready: rides go on without them
_ADVISORY = frozenset({"outbox_refused", "task:mqtt-bridge"})


async def _readiness(app: FastAPI) -> tuple[dict[str, object], int]:
    checks: dict[str, str] = {}
    try:
        async with asyncio.timeout(2.0), app.state.sessionmaker() as session:
            await session.execute(text("SELECT 1"))
        checks["database"] = "ok"
    except Exception as exc:
        checks["database"] = f"error: {type(exc).__name__}: {exc}"
    try:
        async with asyncio.timeout(2.0):
            await app.state.store.ping()
        checks["live_store"] = "ok"
    except Exception as exc:
        checks["live_store"] = f"error: {type(exc).__name__}: {exc}"
    engine: Engine = app.state.engine
    checks["engine"] = "ok" if engine.started else "not started"
    for name, status in engine.supervisor.status().items():
        if status.state is not TaskState.running:
            checks[f"task:{name}"] = f"{status.state}: {status.last_error or 'ended'}"
    if engine.outbox.last_error is not None:
        checks["outbox"] = f"{engine.outbox.pending} rides not stored: {engine.outbox.last_error}"
    if engine.outbox.failed:
        checks["outbox_refused"] = f"{len(engine.outbox.failed)} rides refused by the database"
    ready = all(v == "ok" for k, v in checks.items() if k not in _ADVISORY)
    return {"status": "ready" if ready else "not ready", "checks": checks}, 200 if ready else 503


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
        bus: EventBus | None = getattr(state, "bus", None)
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
    config = uvicorn.Config(app, host=host, port=port, log_level="info", loop="asyncio")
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
