"""The robot's link to the broker over zenoh: `BrokerLink` (protocol v1, docs/robot-api.md).

Imports nothing of the broker: the keys come from `site_model.keys`, the vocabulary from
`robot_agent.procedure`. ::

    link = await BrokerLink.open("paper-building", token, connect=["tcp/10.0.0.5:7447"],
                                 robot_id="amr-1")
    ride, created = await link.request_ride("amr-1-0042", origin="2", destination="0")
    async with link.rides() as feed:          # this robot's rides, as the broker publishes them
        async for ride in feed: ...
    await link.aclose()

A query's `session.get` is given a callback: its reply is handed to the event loop through a
future, so a query never blocks the loop and many links (robots) share one process. Errors:
`BrokerError` (the broker's error reply: ``code``, ``status``, ``message``),
`BrokerUnreachable` (no reply within `timeout_s`, or no broker to connect to), `BadReply`
(a reply that is not protocol v1). All are `LinkError`s.

The zenoh session is a client's; it reconnects by itself when the broker comes back (its
subscriptions with it), so after a lost session or a broker restart a robot just re-queries:
its rides survive the restart, and a request re-sent with the same ``client_request_id`` gets
the same ride.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from types import TracebackType
from typing import Any, Generic, TypeVar

import zenoh
from pydantic import TypeAdapter, ValidationError

from robot_agent.link_views import (
    BadReply,
    BrokerError,
    BrokerUnreachable,
    ElevatorInfo,
    LinkError,
    RideInfo,
    Transition,
    Truth,
    check_id,
    parse_elevator,
    parse_ride,
    parse_truth,
)
from robot_agent.procedure import ObservationKind, Progress
from site_model import keys

__all__ = [
    "BadReply",
    "BrokerError",
    "BrokerLink",
    "BrokerUnreachable",
    "ElevatorInfo",
    "Feed",
    "LinkError",
    "RideInfo",
    "Transition",
    "Truth",
]

log = logging.getLogger(__name__)
T = TypeVar("T")


class Feed(Generic[T]):
    """Publications as an async iterator (``async for item in feed``), in the order received.
    At most `size` wait; when the reader lags the oldest are dropped (`dropped` counts them):
    publications are best effort, re-query what matters. `close` (or ``async with``) ends it."""

    _END: Any = object()

    def __init__(
        self,
        session: zenoh.Session,
        key_exprs: list[str],
        parse: Callable[[zenoh.Sample], T],
        size: int = 256,
    ) -> None:
        self._loop = asyncio.get_running_loop()
        self._queue: asyncio.Queue[Any] = asyncio.Queue(size)
        self._parse = parse
        self.dropped = 0
        self._subscribers = [session.declare_subscriber(k, self._on_sample) for k in key_exprs]

    def _on_sample(self, sample: zenoh.Sample) -> None:  # on a zenoh thread
        try:
            item = self._parse(sample)
        except (LinkError, ValueError) as exc:
            log.warning("%s: ignored: %s", sample.key_expr, exc)
            return
        with contextlib.suppress(RuntimeError):  # the loop is closed
            self._loop.call_soon_threadsafe(self._offer, item)

    def _offer(self, item: Any) -> None:
        if self._queue.full():
            self._queue.get_nowait()
            self.dropped += 1
        self._queue.put_nowait(item)

    def __aiter__(self) -> Feed[T]:
        return self

    async def __anext__(self) -> T:
        item = await self._queue.get()
        if item is Feed._END:
            self._queue.put_nowait(item)  # every later read ends too
            raise StopAsyncIteration
        return item  # type: ignore[no-any-return]

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self._subscribers = []
        self._offer(Feed._END)

    async def __aenter__(self) -> Feed[T]:
        return self

    async def __aexit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class BrokerLink:
    """One robot's link; `open` it, `aclose` it. Each method is one query (docs/robot-api.md)."""

    def __init__(
        self, session: zenoh.Session, site_name: str, token: str, robot_id: str, timeout_s: float
    ) -> None:
        self._session, self.site = session, site_name
        self._token = token.encode("utf-8")
        self.robot_id, self.timeout_s = robot_id, timeout_s
        self._feeds: list[Feed[Any]] = []

    @classmethod
    async def open(
        cls,
        site_name: str,
        token: str,
        *,
        connect: list[str],
        robot_id: str,
        timeout_s: float = 10.0,
        config_file: str | Path | None = None,
    ) -> BrokerLink:
        """A link through a zenoh client session to `connect` (the broker's or a router's
        endpoints; multicast scouting off). `config_file`: a zenoh JSON5 configuration the
        session starts from, e.g. TLS with ``transport.link.tls.root_ca_certificate`` and
        ``connect: ["tls/router.example:7447"]`` (docs/robot-api.md). `BrokerUnreachable` if
        none answers."""
        check_id("robot_id", robot_id)
        check_id("site_name", site_name)
        if not connect:
            raise ValueError("connect: give the broker's (or a router's) zenoh endpoints")
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, not {timeout_s}")
        overlay = {
            "mode": "client",
            "connect/endpoints": list(connect),
            "scouting/multicast/enabled": False,
        }
        try:
            config = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
            for key, value in overlay.items():
                config.insert_json5(key, json.dumps(value))
            session = await asyncio.to_thread(zenoh.open, config)
        except zenoh.ZError as exc:
            reason = str(exc).split(" at /", 1)[0]
            raise BrokerUnreachable(f"no broker at {list(connect)}: {reason}") from exc
        return cls(session, site_name, token, robot_id, timeout_s)

    async def aclose(self) -> None:
        for feed in self._feeds:
            feed.close()
        self._feeds.clear()
        await asyncio.to_thread(self._session.close)

    # ------------------------------------------------------------------ queries

    async def request_ride(
        self,
        client_request_id: str,
        origin: str,
        destination: str,
        *,
        at_hall: bool = False,
        priority: int = 0,
        footprint_m2: float | None = None,
    ) -> tuple[RideInfo, bool]:
        """The ride of this request and whether this call created it (a re-send with the
        same `client_request_id` gets the same ride)."""
        body: dict[str, Any] = {
            "client_request_id": client_request_id,
            "origin": origin,
            "destination": destination,
            "at_hall": at_hall,
            "priority": priority,
        }
        if footprint_m2 is not None:
            body["footprint_m2"] = footprint_m2
        reply = await self._query(keys.ride_request_key(self.site), body)
        created = reply.get("created")
        if not isinstance(created, bool):
            raise BadReply(f"a ride request's reply has no boolean 'created': {reply!r}")
        return self._ride_of(reply), created

    async def ride(self, ride_id: str) -> RideInfo:
        """The ride, with its history."""
        return self._ride_of(await self._query(keys.ride_key(self.site, _ride(ride_id)), None))

    async def progress(self, ride_id: str, progress: Progress | str) -> RideInfo:
        key = keys.ride_action_key(self.site, _ride(ride_id), "progress")
        return self._ride_of(await self._query(key, {"progress": str(progress)}))

    async def observe(
        self, ride_id: str, kind: ObservationKind | str, value: float | None = None
    ) -> RideInfo:
        key = keys.ride_action_key(self.site, _ride(ride_id), "observations")
        return self._ride_of(await self._query(key, {"observation": str(kind), "value": value}))

    async def cancel(self, ride_id: str, reason: str = "cancelled") -> RideInfo:
        key = keys.ride_action_key(self.site, _ride(ride_id), "cancel")
        return self._ride_of(await self._query(key, {"reason": reason}))

    async def heartbeat(self) -> datetime:
        """Renew this robot's lease; when it now expires."""
        reply = await self._query(keys.heartbeat_key(self.site, self.robot_id), None)
        try:
            return TypeAdapter(datetime).validate_python(reply["lease_expires_at"])
        except (KeyError, ValidationError) as exc:
            raise BadReply(f"a heartbeat's reply has no lease_expires_at: {exc}") from None

    async def alert(self, message: str, ride_id: str | None = None) -> None:
        """Tell the operators something this robot cannot solve alone."""
        body: dict[str, Any] = {"message": message, "ride_id": ride_id}
        await self._query(keys.alert_key(self.site, self.robot_id), body)

    # ------------------------------------------------------------------ publications

    def rides(self, size: int = 256) -> Feed[RideInfo]:
        """This robot's rides at every change."""
        key = keys.robot_rides_key(self.site, self.robot_id)
        return self._feed([key], lambda s: parse_ride(s.payload.to_bytes()), size)

    def elevators(self, ids: list[str], size: int = 256) -> Feed[ElevatorInfo]:
        """These cars at every change."""
        key_exprs = [keys.elevator_key(self.site, check_id("elevator_id", e)) for e in ids]
        return self._feed(key_exprs, lambda s: parse_elevator(s.payload.to_bytes()), size)

    def truth(self, ids: list[str], size: int = 256) -> Feed[Truth]:
        """The emulated cars' ground truth (simulation only: ``serve --emulate``)."""
        key_exprs = [keys.truth_key(self.site, check_id("elevator_id", e)) for e in ids]

        def parse(sample: zenoh.Sample) -> Truth:
            elevator_id = str(sample.key_expr).split("/")[-2]
            data = json.loads(sample.payload.to_bytes())
            return parse_truth({**data, "elevator_id": elevator_id})

        return self._feed(key_exprs, parse, size)

    def _feed(self, key_exprs: list[str], parse: Callable[[zenoh.Sample], T], size: int) -> Feed[T]:
        feed = Feed(self._session, key_exprs, parse, size)
        self._feeds.append(feed)
        return feed

    # ------------------------------------------------------------------ the one choke point

    async def _query(self, key: str, body: dict[str, Any] | None) -> dict[str, Any]:
        """One query: the reply's JSON object, or `BrokerError` / `BrokerUnreachable` /
        `BadReply`."""
        loop = asyncio.get_running_loop()
        answer: asyncio.Future[tuple[bool, bytes] | None] = loop.create_future()

        def settle(result: tuple[bool, bytes] | None) -> None:
            if not answer.done():
                answer.set_result(result)

        def hand_over(result: tuple[bool, bytes] | None) -> None:  # on a zenoh thread
            with contextlib.suppress(RuntimeError):  # the loop is closed
                loop.call_soon_threadsafe(settle, result)

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                hand_over((True, reply.ok.payload.to_bytes()))
            elif reply.err is not None:
                hand_over((False, reply.err.payload.to_bytes()))

        payload = json.dumps(body).encode() if body is not None else b""
        try:
            self._session.get(
                key,
                zenoh.handlers.Callback(on_reply, lambda: hand_over(None)),
                payload=payload,
                attachment=self._token,
                timeout=self.timeout_s,
            )
            async with asyncio.timeout(self.timeout_s + 1.0):
                result = await answer
        except (zenoh.ZError, TimeoutError) as exc:
            raise BrokerUnreachable(f"{key}: no reply: {exc or 'timed out'}") from None
        if result is None:
            raise BrokerUnreachable(f"{key}: no broker replied (within {self.timeout_s} s)")
        ok, data = result
        try:
            reply = json.loads(data)
        except ValueError as exc:
            raise BadReply(f"{key}: a reply that is not JSON: {exc}") from None
        if not isinstance(reply, dict):
            raise BadReply(f"{key}: a reply that is not a JSON object: {reply!r}")
        if not ok:
            code, status, message = reply.get("code"), reply.get("status"), reply.get("message")
            if not (isinstance(code, str) and isinstance(status, int) and isinstance(message, str)):
                raise BadReply(f"{key}: an error reply without code, status, message: {reply!r}")
            raise BrokerError(code, status, message)
        return reply

    def _ride_of(self, reply: dict[str, Any]) -> RideInfo:
        ride = reply.get("ride")
        if not isinstance(ride, dict):
            raise BadReply(f"a reply without its ride: {reply!r}")
        return parse_ride(ride)


def _ride(ride_id: str) -> str:
    return check_id("ride_id", ride_id)
