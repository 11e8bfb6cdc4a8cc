"""The zenoh shell of the robot API: the broker's session, one queryable on ``P/**`` and the
publications (docs/robot-api.md).

- `open_session`: the session from `ZenohSettings`; `ZenohUnavailable` with one clear line
  when it cannot open (a listen port taken, a router unreachable).
- Queries: zenoh calls `_on_query` on one of its threads; the query is handed to the app's
  event loop (`asyncio.run_coroutine_threadsafe`) and answered there by `RobotApi.answer`, each
  query in its own task, so a slow or failing one holds up no other.
- Publications: fed from the broker's `EventBus` (what the SSE stream reads), in the bus's
  order: a ride at ``P/robots/<robot>/rides/<ride>``, a car at ``P/elevators/<id>``. Best
  effort: a put that fails is logged and the next event goes on.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from typing import Any

import zenoh

from broker.config import ZenohSettings
from broker.events import BusClosed, Event, EventBus, Subscription
from broker.robot_api.service import RobotApi
from broker.stream import view_json
from fleet_tasks import cancel_and_wait
from site_model.keys import api_prefix, elevator_key, robot_rides_key

__all__ = ["ZenohApi", "ZenohUnavailable", "open_session"]

log = logging.getLogger(__name__)


class ZenohUnavailable(Exception):
    """The broker's zenoh session cannot be opened."""


def open_session(settings: ZenohSettings) -> zenoh.Session:
    """The broker's session: `settings.config_file` (TLS and the like), if given, with the
    mode, endpoints and scouting of the settings set over it."""
    overlay: dict[str, Any] = {
        "mode": settings.mode,
        "connect/endpoints": settings.connect,
        "scouting/multicast/enabled": settings.multicast_scouting,
    }
    if settings.mode == "peer":
        overlay["listen/endpoints"] = settings.listen
    try:
        config = (
            zenoh.Config.from_file(str(settings.config_file))
            if settings.config_file is not None
            else zenoh.Config()
        )
        for key, value in overlay.items():
            config.insert_json5(key, json.dumps(value))
        return zenoh.open(config)
    except zenoh.ZError as exc:
        where = f"listen {settings.listen}" if settings.mode == "peer" else ""
        where += f" connect {settings.connect}" if settings.connect else ""
        where += f" config {settings.config_file}" if settings.config_file else ""
        reason = str(exc).split(" at /", 1)[0]  # without the Rust source locations
        raise ZenohUnavailable(
            f"cannot open the zenoh session ({settings.mode}, {where.strip()}): {reason}; "
            "set BROKER_ZENOH__LISTEN / BROKER_ZENOH__CONNECT / BROKER_ZENOH__CONFIG_FILE, "
            "or BROKER_ZENOH__ENABLED=false"
        ) from exc


class ZenohApi:
    """`start` (publications) before the engine starts, `serve` (queries) once it has;
    `stop_serving` before the engine stops, `aclose` after (what the engine's stop
    published still goes out)."""

    def __init__(
        self, session: zenoh.Session, api: RobotApi, bus: EventBus, elevator_ids: list[str]
    ) -> None:
        self._session, self._api, self._bus = session, api, bus
        self._site = api.site_name
        self._elevator_ids = elevator_ids
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._queryable: zenoh.Queryable[None] | None = None
        self._queries: set[asyncio.Task[None]] = set()
        self._subscription: Subscription | None = None
        self._publishing: asyncio.Task[None] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._serving = False

    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        best_effort = zenoh.CongestionControl.DROP
        for car_id in self._elevator_ids:
            self._publishers[car_id] = self._session.declare_publisher(
                elevator_key(self._site, car_id), congestion_control=best_effort
            )
        started = self._loop.create_future()
        self._publishing = asyncio.create_task(self._publish_events(started), name="zenoh-publish")
        await started  # subscribed: nothing the engine publishes from now on is missed

    def serve(self) -> None:
        self._serving = True
        self._queryable = self._session.declare_queryable(
            f"{api_prefix(self._site)}/**", self._on_query
        )

    async def stop_serving(self) -> None:
        """No new query; the ones being answered finish (or are cancelled at close)."""
        self._serving = False
        if self._queryable is not None:
            self._queryable.undeclare()
            self._queryable = None
        while self._queries:
            await asyncio.gather(*self._queries, return_exceptions=True)

    async def aclose(self) -> None:
        await self.stop_serving()
        if self._subscription is not None:  # what the bus still holds for us goes out
            while not self._subscription.queue.empty():
                event = self._subscription.queue.get_nowait()
                if event is not None:  # None: the bus closed
                    self._publish(event)
        if self._publishing is not None:
            await cancel_and_wait(self._publishing)
            self._publishing = None
        for publisher in self._publishers.values():
            publisher.undeclare()
        self._publishers.clear()

    # ------------------------------------------------------------------ queries

    def _on_query(self, query: zenoh.Query) -> None:
        """On a zenoh thread: read the query, hand it to the event loop."""
        key = str(query.key_expr)
        payload = query.payload.to_bytes() if query.payload is not None else b""
        attachment = query.attachment.to_bytes() if query.attachment is not None else None
        loop = self._loop
        try:
            if not self._serving or loop is None:
                raise RuntimeError("not serving")
            loop.call_soon_threadsafe(self._answer_soon, query, key, payload, attachment)
        except RuntimeError:  # not serving yet or any more, or the loop closed meanwhile
            _stopping(query)
            query.drop()

    def _answer_soon(
        self, query: zenoh.Query, key: str, payload: bytes, attachment: bytes | None
    ) -> None:
        if not self._serving:  # stopped since zenoh's thread handed it over
            _stopping(query)
            query.drop()
            return
        task = asyncio.create_task(self._answer(query, key, payload, attachment))
        self._queries.add(task)
        task.add_done_callback(self._queries.discard)

    async def _answer(
        self, query: zenoh.Query, key: str, payload: bytes, attachment: bytes | None
    ) -> None:
        try:
            ok, body = await self._api.answer(key, payload, attachment)
            if ok:
                query.reply(query.key_expr, body)
            else:
                query.reply_err(body)
        except asyncio.CancelledError:
            _stopping(query)
            raise
        except Exception:
            log.exception("robot API: cannot reply to %s", key)
        finally:
            query.drop()

    # ------------------------------------------------------------------ publications

    async def _publish_events(self, started: asyncio.Future[None]) -> None:
        async with self._bus.subscribe() as subscription:
            self._subscription = subscription
            started.set_result(None)
            with contextlib.suppress(BusClosed):  # the server shuts down
                while True:
                    self._publish(await subscription.next())

    def _publish(self, event: Event) -> None:
        try:
            if event.kind == "ride":
                ride = event.data
                key = robot_rides_key(self._site, ride.robot_id, ride.id)
                self._session.put(
                    key, view_json(event).encode(), congestion_control=zenoh.CongestionControl.DROP
                )
            elif event.kind == "elevator":
                publisher = self._publishers.get(event.data.id)
                if publisher is not None:
                    publisher.put(view_json(event).encode())
        except zenoh.ZError as exc:
            log.warning("robot API: cannot publish %s event %d: %s", event.kind, event.id, exc)


def _stopping(query: zenoh.Query) -> None:
    body = {"code": "unavailable", "status": 503, "message": "the broker is stopping; try again"}
    try:
        query.reply_err(json.dumps(body).encode())
    except zenoh.ZError:
        log.debug("robot API: could not refuse %s", query.key_expr)
