"""The broker's FastAPI application: `create_app` and `serve`.

The lifespan builds everything from the settings and the site (database engine, event bus,
live store, one adapter per car, the engine) and tears it down in reverse order; nothing is
built at import time.
"""

from __future__ import annotations

import logging
import time
from collections.abc import AsyncIterator, Callable, Mapping
from contextlib import asynccontextmanager

from fastapi import APIRouter, FastAPI
from fastapi.responses import JSONResponse
from sqlalchemy import text

from broker import errors
from broker.config import Settings
from broker.db import create_engine, create_sessionmaker
from broker.elevators.router import router as elevators_router
from broker.engine import Engine
from broker.events import EventBus
from broker.live import LiveStore, MemoryStore, RedisStore
from broker.rides.router import router as rides_router
from broker.robots.router import router as robots_router
from broker.stream import router as events_router
from elevator_adapters.base import AdapterOptions, ElevatorAdapter
from elevator_adapters.factory import open_adapter
from site_model import ElevatorSpec, Site, load_site

log = logging.getLogger(__name__)

AdapterFactory = Callable[[ElevatorSpec], ElevatorAdapter]


def create_app(
    settings: Settings,
    site: Site,
    *,
    adapter_factory: AdapterFactory | None = None,
    store: LiveStore | None = None,
    clock: Callable[[], float] = time.time,
) -> FastAPI:
    """The broker's app. `clock` is the dispatcher's time in seconds (a faster one for runs
    against an emulator running faster than real time)."""
    factory = adapter_factory or (lambda spec: open_adapter(spec, options=AdapterOptions()))

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        db = create_engine(settings.database.url, echo=settings.database.echo)
        sessionmaker = create_sessionmaker(db)
        bus = EventBus()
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
            bus=bus,
            store=live,
            adapters=adapters,
            clock=clock,
        )
        app.state.sessionmaker = sessionmaker
        app.state.bus = bus
        app.state.store = live
        app.state.engine = engine
        app.state.site = site
        await engine.start()
        try:
            yield
        finally:
            await engine.stop()
            await live.aclose()
            await db.dispose()

    app = FastAPI(
        title="Fleet elevator broker",
        version="0.1.0",
        description="Lets a fleet of robots share a building's elevators. See docs/api.md.",
        lifespan=lifespan,
    )
    errors.install(app)
    api = APIRouter(prefix="/api/v1")
    for router in (elevators_router, rides_router, robots_router, events_router):
        api.include_router(router)
    app.include_router(api)

    @app.get("/healthz", tags=["health"])
    async def healthz() -> dict[str, str]:
        """The process is up."""
        return {"status": "ok"}

    @app.get("/readyz", tags=["health"])
    async def readyz() -> JSONResponse:
        """The broker can serve: its database answers and its engine runs."""
        checks: dict[str, str] = {}
        try:
            async with app.state.sessionmaker() as session:
                await session.execute(text("SELECT 1"))
            checks["database"] = "ok"
        except Exception as exc:
            checks["database"] = f"error: {type(exc).__name__}"
        checks["engine"] = "ok" if app.state.engine.started else "not started"
        ready = all(v == "ok" for v in checks.values())
        return JSONResponse(
            {"status": "ready" if ready else "not ready", "checks": checks}, 200 if ready else 503
        )

    return app


def serve(
    settings: Settings, *, host: str, port: int, emulate: dict[str, float] | None = None
) -> None:
    """Run the broker with uvicorn until interrupted; with `emulate`, the site's elevators
    run emulated in the same process (`elevator_adapters.emulator.Emulator` options)."""
    import asyncio

    import uvicorn

    if settings.site_file is None:
        raise ValueError("no site file: give --site or BROKER_SITE_FILE")
    site = load_site(settings.site_file)
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    server = uvicorn.Server(
        uvicorn.Config(create_app(settings, site), host=host, port=port, log_level="info")
    )
    if emulate is None:
        server.run()
        return

    async def main() -> None:
        from elevator_adapters.emulator.runner import Emulator

        async with Emulator(site, seed=1, **emulate):
            await server.serve()

    asyncio.run(main())
