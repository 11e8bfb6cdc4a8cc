"""`MqttBridge`: the cars' and rides' state on MQTT, for building systems (docs/mqtt-bridge.md).

Topics, under ``<prefix>/<site>``, every message retained and QoS 1::

    <prefix>/<site>/status           "online" while the bridge is connected; "offline" on a
                                     clean stop and as its Last Will (the broker died)
    <prefix>/<site>/elevators/<id>   the car (``ElevatorOut`` JSON) at every change
    <prefix>/<site>/rides/<id>       the ride (``RideOut`` JSON) at every change; an ended
                                     ride's message is cleared (empty retained) after
                                     ``terminal_retain_s``

`run` is one connection: it subscribes to the `EventBus` first, then publishes "online" and
the whole current state (every car; every ride not ended, as stored), then each event in the
bus's order (a ride's events are published once it is stored, so the stored state is never
behind the events that follow; one may repeat it). It also clears in their time the rides
that ended lately, read from the database: the bridge before it (another replica's, or a
process's before a restart) may not have. A lost connection raises `aiomqtt.MqttError`; the
supervisor runs it again with backoff, and the new connection publishes the whole state
again, so a subscriber that comes back, or a Mosquitto that restarted without persistence,
sees the present.
"""

from __future__ import annotations

import asyncio
import contextlib
import heapq
import time
from collections.abc import Awaitable, Callable, Coroutine
from dataclasses import dataclass
from typing import Any
from urllib.parse import unquote, urlsplit

import aiomqtt

from broker.config import MqttBridgeSettings
from broker.core.ride import Ride
from broker.events import BusClosed, Event, EventBus, Subscription
from broker.snapshots import CarSnapshot
from broker.stream import render, view_json
from fleet_tasks import cancel_and_wait

__all__ = ["MqttBridge", "Present"]

QOS = 1
ONLINE, OFFLINE = b"online", b"offline"
# on connecting, the rides that ended this long before `terminal_retain_s` are cleared too:
# those that came due while no bridge ran (a takeover, a restart)
LATE_S = 60.0


@dataclass(frozen=True, slots=True)
class Present:
    """What a new connection publishes: every car and every ride not ended, as stored; and
    (id, Unix time it ended) of the rides ended since the time asked, to clear in their time
    (the bridge before this one, another replica's or process's, may not have)."""

    cars: list[CarSnapshot]
    rides: list[Ride]
    ended: list[tuple[str, float]]


class MqttBridge:
    def __init__(
        self,
        settings: MqttBridgeSettings,
        *,
        site: str,
        bus: EventBus,
        state: Callable[[float], Awaitable[Present]],
    ) -> None:
        if settings.url is None:
            raise ValueError("the MQTT bridge needs BROKER_MQTT_BRIDGE__URL")
        url = urlsplit(settings.url)
        self._host, self._port = url.hostname or "localhost", url.port or 1883
        self._username = unquote(url.username) if url.username else None
        self._password = unquote(url.password) if url.password else None
        self._settings, self._bus, self._state = settings, bus, state
        self.base = f"{settings.prefix.rstrip('/')}/{site}"
        self.status_topic = f"{self.base}/status"
        # one client id per site and prefix: the bridge that comes next (another replica's
        # after a takeover, or a restarted broker's) takes over the MQTT session of the one
        # before, and Mosquitto drops that one's connection (its Last Will goes out then,
        # before this one's "online"), so a stale connection's Last Will cannot come later
        self.client_id = settings.client_id or f"fleet-broker-bridge:{self.base}"
        self._to_clear: list[tuple[float, str]] = []  # (monotonic deadline, ride id): a heap
        self._cleared_at: dict[str, float] = {}  # the deadline each ended ride waits for

    def elevator_topic(self, elevator_id: str) -> str:
        return f"{self.base}/elevators/{elevator_id}"

    def ride_topic(self, ride_id: str) -> str:
        return f"{self.base}/rides/{ride_id}"

    async def run(self) -> None:
        will = aiomqtt.Will(self.status_topic, OFFLINE, qos=QOS, retain=True)
        async with (
            aiomqtt.Client(
                self._host, self._port, identifier=self.client_id, will=will,
                username=self._username, password=self._password,
                keepalive=self._settings.keepalive_s, timeout=5.0,
            ) as client,
            self._bus.subscribe() as subscription,
        ):  # fmt: skip
            try:
                # aiomqtt reports a lost connection to the reader of its messages only
                await _first_of(self._watch(client), self._publish_all(client, subscription))
            except BusClosed:  # the server shuts down: the bridge is done
                pass
            finally:  # a clean stop says so; a dead process leaves it to the Last Will
                with contextlib.suppress(aiomqtt.MqttError, TimeoutError):
                    async with asyncio.timeout(2.0):
                        await client.publish(self.status_topic, OFFLINE, qos=QOS, retain=True)

    @staticmethod
    async def _watch(client: aiomqtt.Client) -> None:
        async for _ in client.messages:  # subscribed to nothing: only ends by an error
            pass
        raise aiomqtt.MqttError("the MQTT connection ended")

    async def _publish_all(self, client: aiomqtt.Client, subscription: Subscription) -> None:
        await client.publish(self.status_topic, ONLINE, qos=QOS, retain=True)
        retain_s = self._settings.terminal_retain_s
        present = await self._state(time.time() - retain_s - LATE_S)
        for car in present.cars:
            await self._car(client, car, render("elevator", car))
        for ride in present.rides:
            await self._ride(client, ride, render("ride", ride))
        for ride_id, ended_at in present.ended:
            self._clear_later(ride_id, time.monotonic() + ended_at + retain_s - time.time())
        while True:
            event = await self._next(subscription)
            if event is not None:
                await self._event(client, event)
            await self._clear_due(client)

    async def _next(self, subscription: Subscription) -> Event | None:
        """The next event, or None when an ended ride's message is due to be cleared first."""
        if not self._to_clear:
            return await subscription.next()
        wait = max(0.0, self._to_clear[0][0] - time.monotonic())
        try:
            async with asyncio.timeout(wait):
                return await subscription.next()
        except TimeoutError:
            return None

    async def _event(self, client: aiomqtt.Client, event: Event) -> None:
        if event.kind == "ride":
            await self._ride(client, event.data, view_json(event))
        elif event.kind == "elevator":
            await self._car(client, event.data, view_json(event))

    async def _car(self, client: aiomqtt.Client, car: CarSnapshot, payload: str) -> None:
        await client.publish(self.elevator_topic(car.id), payload, qos=QOS, retain=True)

    async def _ride(self, client: aiomqtt.Client, ride: Ride, payload: str) -> None:
        await client.publish(self.ride_topic(ride.id), payload, qos=QOS, retain=True)
        if ride.terminal:
            self._clear_later(ride.id, time.monotonic() + self._settings.terminal_retain_s)

    def _clear_later(self, ride_id: str, deadline: float) -> None:
        """Clear the ended ride's retained message at `deadline` (monotonic), unless due
        already."""
        if ride_id not in self._cleared_at:
            self._cleared_at[ride_id] = deadline
            heapq.heappush(self._to_clear, (deadline, ride_id))

    async def _clear_due(self, client: aiomqtt.Client) -> None:
        now = time.monotonic()
        while self._to_clear and self._to_clear[0][0] <= now:
            _, ride_id = self._to_clear[0]
            # an empty retained message deletes the retained one (MQTT 3.1.1, 3.3.1.3)
            await client.publish(self.ride_topic(ride_id), b"", qos=QOS, retain=True)
            heapq.heappop(self._to_clear)
            del self._cleared_at[ride_id]


async def _first_of(*coros: Coroutine[Any, Any, None]) -> None:
    """Run the coroutines until one ends; cancel the others; raise what it raised."""
    tasks = [asyncio.create_task(c) for c in coros]
    try:
        done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        await cancel_and_wait(*tasks)
    for task in done:
        task.result()
