"""The transport-independent client of the device protocol, shared by TCP and MQTT adapters.

A transport supplies `_open_link()` (one connection that carries protocol lines) and maps its
own errors into the exception tree there; everything else is here: the reconnect loop with
an explicit `LinkState` and capped exponential backoff (after aioesphomeapi's reconnect
logic), the handshake, the bounded send queue, the one `_request()` choke point that applies
the command timeout and maps failures, keepalive, and the door-hold intent that is re-asserted
after every reconnect and renewed before the device's max hold time.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
from abc import abstractmethod
from collections.abc import AsyncIterator
from dataclasses import replace
from typing import Any

from elevator_adapters._broadcast import StateHub
from elevator_adapters._connection import Command, Connection
from elevator_adapters.base import (
    AdapterHealth,
    AdapterOptions,
    Capabilities,
    DeviceState,
    DoorState,
    ElevatorAdapter,
)
from elevator_adapters.exceptions import (
    AdapterClosed,
    AdapterError,
    CommandRejected,
    CommandTimeout,
    ConnectionLost,
    DeviceUnavailable,
    InvalidFloor,
    ProtocolError,
    SendQueueFull,
)
from elevator_adapters.link import (
    Link,
    LinkState,
    backoff_delay,
    capabilities_from_hello,
    hold_expiry,
    idle_seconds,
    state_changes,
)
from elevator_adapters.protocol import (
    PROTOCOL_VERSION,
    ErrorCode,
    Hello,
    Reply,
    Verb,
    parse_device_line,
)
from fleet_tasks import cancel_and_wait

__all__ = ["ProtocolClient"]

log = logging.getLogger(__name__)


class ProtocolClient(ElevatorAdapter):
    def __init__(
        self, elevator_id: str, floors: tuple[str, ...], *, feedback: bool, options: AdapterOptions
    ) -> None:
        self.elevator_id, self.floors, self.options = elevator_id, floors, options
        self.capabilities = Capabilities(feedback, feedback, options.default_max_hold_s)
        self.link_state = LinkState.DISCONNECTED
        self._hub = StateHub(DeviceState.initial())
        self._queue: asyncio.Queue[Command] = asyncio.Queue(options.queue_size)
        self._ids = itertools.count(1)  # request ids, never reused by this adapter
        self._connection: Connection | None = None  # the live one
        self._want_hold = False
        self._hold_sent_at = 0.0
        self._tries = 0
        self._keepalive_s = options.keepalive_s  # lowered to fit the device's idle_s
        self._supervisor: asyncio.Task[None] | None = None
        self._unavailable_timer: asyncio.TimerHandle | None = None

    @abstractmethod
    async def _open_link(self) -> Link: ...

    # -- the interface -----------------------------------------------------------------------
    @property
    def state(self) -> DeviceState:
        return self._hub.state

    def changes(self) -> AsyncIterator[DeviceState]:
        return self._hub.subscribe()

    def start(self) -> None:
        if self._supervisor is None and self.link_state is not LinkState.CLOSED:
            self._arm_unavailable_timer()
            self._supervisor = asyncio.create_task(
                self._supervise(), name=f"adapter-{self.elevator_id}"
            )

    async def press_floor(self, floor: str) -> None:
        if floor not in self.floors:
            raise InvalidFloor(floor, self.floors)
        await self._request(Verb.FLOOR, floor)

    async def hold_door(self) -> None:
        self._want_hold = True
        self._hold_sent_at = asyncio.get_running_loop().time()  # the renewal clock starts now
        try:
            await self._request(Verb.KEEPOPEN)
        except CommandRejected:
            self._want_hold = False
            raise
        self._hold_sent_at = asyncio.get_running_loop().time()

    async def release_door(self) -> None:
        self._want_hold = False
        await self._request(Verb.CLOSE)

    async def alarm(self) -> None:
        await self._request(Verb.ALARM)

    async def aclose(self) -> None:
        if self.link_state is LinkState.CLOSED:
            return
        if self._want_hold and self.link_state is LinkState.READY:
            self._want_hold = False
            with contextlib.suppress(AdapterError):
                await self._request(Verb.CLOSE)
        self.link_state = LinkState.CLOSED
        if self._unavailable_timer is not None:
            self._unavailable_timer.cancel()
        if self._supervisor is not None:
            await cancel_and_wait(self._supervisor)
            self.link_state = LinkState.CLOSED
        self._fail_queued(AdapterClosed(f"{self.elevator_id}: adapter closed"))
        self._hub.update(health=AdapterHealth.CLOSED, door_held=False)
        self._hub.close()

    # -- the choke point ---------------------------------------------------------------------
    async def _request(self, verb: Verb, *args: str, internal: bool = False) -> Reply:
        """Queue one command, wait for its reply; every failure leaves as an `AdapterError`."""
        if self.link_state is LinkState.CLOSED:
            raise AdapterClosed(f"{self.elevator_id}: adapter closed")
        if self.state.health is AdapterHealth.UNAVAILABLE and not internal:
            raise self._unavailable()
        command = Command(verb, args, asyncio.get_running_loop().create_future())
        try:
            self._queue.put_nowait(command)
        except asyncio.QueueFull:
            raise SendQueueFull(
                f"{self.elevator_id}: {self._queue.qsize()} commands waiting"
            ) from None
        timeout = self.options.command_timeout_s
        try:
            async with asyncio.timeout(timeout):
                reply = await command.future
        except TimeoutError as exc:
            if command.sent:  # sent and never answered: the connection is not to be trusted
                self._drop(f"no reply to {verb} within {timeout:g} s")
            raise CommandTimeout(
                f"{self.elevator_id}: {verb}: no acknowledgement in {timeout:g} s"
            ) from exc
        if reply.kind == "ERR":
            if reply.code == ErrorCode.NOT_READY:
                self._drop("the device lost our session")
            raise CommandRejected(reply.code, reply.message)
        return reply

    # -- connection lifecycle ----------------------------------------------------------------
    async def _supervise(self) -> None:
        while True:  # until cancelled by aclose()
            self.link_state = LinkState.CONNECTING
            reason = "closed by the device"
            try:
                async with asyncio.timeout(self.options.connect_timeout_s):
                    link = await self._open_link()
            except (AdapterError, TimeoutError) as exc:
                reason = f"connect failed: {str(exc) or type(exc).__name__}"
            else:
                try:
                    reason = await self._run(link)
                except (AdapterError, TimeoutError) as exc:
                    reason = str(exc) or type(exc).__name__
                except Exception as exc:  # a bug here must not stop the reconnecting
                    log.exception("%s: unexpected error on the connection", self.elevator_id)
                    reason = f"internal error: {exc!r}"
                finally:
                    with contextlib.suppress(AdapterError):
                        await link.close()
                    if self._connection is not None:
                        self._connection.fail_pending(
                            ConnectionLost(f"{self.elevator_id}: {reason}")
                        )
                        self._connection = None
            self._connection_lost(reason)
            self.link_state = LinkState.BACKOFF
            await asyncio.sleep(backoff_delay(self._tries, self.options))
            self._tries += 1

    async def _run(self, link: Link) -> str:
        self.link_state = LinkState.HANDSHAKING
        timeout = self.options.connect_timeout_s
        try:
            async with asyncio.timeout(timeout):
                line = await link.receive()
            greeting = parse_device_line(line)
        except TimeoutError as exc:
            raise CommandTimeout(f"the device did not greet within {timeout:g} s") from exc
        except ValueError as exc:
            raise ProtocolError(f"garbage instead of the device's HELLO: {exc}") from exc
        if isinstance(greeting, Reply) and greeting.id == "*":  # e.g. TOO_MANY_CLIENTS
            raise ConnectionLost(f"device refused us: {greeting.code} {greeting.message}")
        if not isinstance(greeting, Hello):
            raise ProtocolError(f"expected HELLO from the device, got {greeting}")
        if PROTOCOL_VERSION not in greeting.versions:
            raise ProtocolError(
                f"device speaks versions {greeting.versions}, we speak {PROTOCOL_VERSION}"
            )
        self._apply_hello(greeting)
        conn = self._connection = Connection(
            link, self._ids, self._apply_fields, self.options.command_timeout_s
        )
        tasks: set[asyncio.Task[Any]] = {asyncio.create_task(conn.read_loop())}
        try:
            hello = (str(PROTOCOL_VERSION), f"client={self.options.client_name}")
            fields = (await conn.exchange(Verb.HELLO, *hello)).fields
            if self._want_hold:  # re-assert the hold before anything else
                fields = {**fields, **(await conn.exchange(Verb.KEEPOPEN)).fields}
                self._hold_sent_at = conn.last_tx
            await conn.exchange(Verb.PING)  # a device that greets but then hangs stays out
            conn.ready, self.link_state, self._tries = True, LinkState.READY, 0
            if self._unavailable_timer is not None:
                self._unavailable_timer.cancel()
            fields = {**fields, **conn.early_fields}
            self._apply_fields(fields, health=AdapterHealth.CONNECTED, last_error=None)
            tasks |= {
                asyncio.create_task(conn.write_loop(self._queue)),
                asyncio.create_task(self._maintain(conn)),
            }
            waiting: set[asyncio.Future[Any]] = {*tasks, conn.dead}
            done, _ = await asyncio.wait(waiting, return_when=asyncio.FIRST_COMPLETED)
            first = done.pop()
            return first.result() if first is conn.dead else str(first.exception() or "ended")
        finally:
            await cancel_and_wait(*tasks)

    async def _maintain(self, conn: Connection) -> None:
        """Keepalive, and the renewal of a held door before the device lets it go."""
        loop = asyncio.get_running_loop()
        while True:
            renew_every = self.capabilities.max_hold_s * self.options.hold_renew_fraction
            due = conn.last_tx + self._keepalive_s
            if self._want_hold:
                due = min(due, self._hold_sent_at + renew_every)
            await asyncio.sleep(max(0.0, due - loop.time()))
            now = loop.time()
            if self._want_hold and now >= self._hold_sent_at + renew_every:
                self._hold_sent_at = now
                await self._request(Verb.KEEPOPEN, internal=True)
            elif now >= conn.last_tx + self._keepalive_s:
                await self._request(Verb.PING, internal=True)

    # -- state -------------------------------------------------------------------------------
    def _apply_hello(self, hello: Hello) -> None:
        capabilities = capabilities_from_hello(hello, self.options.default_max_hold_s)
        # a session silent for idle_s / 2 may be evicted, for idle_s cut: stay well inside
        self._keepalive_s = min(self.options.keepalive_s, idle_seconds(hello) / 3)
        if capabilities.floor_feedback != self.capabilities.floor_feedback:
            log.warning("%s: the device's feedback differs from the site file", self.elevator_id)
        self.capabilities = capabilities

    def _apply_fields(self, fields: dict[str, str], **changes: object) -> None:
        if (expires := hold_expiry(fields)) is not None:  # KEEPOPEN's ACK
            self.capabilities = replace(self.capabilities, max_hold_s=expires)
        self._hub.update(**state_changes(fields, self.capabilities, self.floors), **changes)

    def _drop(self, reason: str) -> None:
        if self._connection is not None:
            self._connection.drop(reason)

    def _connection_lost(self, reason: str) -> None:
        log.info("%s: connection lost: %s", self.elevator_id, reason)
        health = self.state.health
        if health is AdapterHealth.CONNECTED:
            health = AdapterHealth.DEGRADED
            self._arm_unavailable_timer()
        # the device drops the holds of a lost connection: nothing is held any more
        self._hub.update(
            health=health,
            last_error=reason,
            door_held=False,
            floor=None,
            door=DoorState.unknown,
            pressed_floors=frozenset(),
        )

    def _arm_unavailable_timer(self) -> None:
        if self._unavailable_timer is not None:
            self._unavailable_timer.cancel()
        loop = asyncio.get_running_loop()
        self._unavailable_timer = loop.call_later(self.options.unavailable_after_s, self._give_up)

    def _give_up(self) -> None:
        if self.link_state not in (LinkState.READY, LinkState.CLOSED):
            self._hub.update(health=AdapterHealth.UNAVAILABLE)
            self._fail_queued(self._unavailable())

    def _unavailable(self) -> DeviceUnavailable:
        return DeviceUnavailable(f"{self.elevator_id}: unavailable: {self.state.last_error}")

    def _fail_queued(self, exc: AdapterError) -> None:
        while not self._queue.empty():
            command = self._queue.get_nowait()
            if not command.future.done():
                command.future.set_exception(exc)
