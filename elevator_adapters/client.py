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
import random
from abc import abstractmethod
from collections.abc import AsyncIterator
from dataclasses import dataclass, replace
from enum import StrEnum

from elevator_adapters._broadcast import StateHub
from elevator_adapters.base import (
    AdapterHealth,
    AdapterOptions,
    Capabilities,
    DeviceState,
    DoorFeedback,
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
from elevator_adapters.protocol import (
    PROTOCOL_VERSION,
    ErrorCode,
    Event,
    Hello,
    Reply,
    Verb,
    format_line,
    parse_device_line,
)

__all__ = ["Link", "LinkState", "ProtocolClient"]

log = logging.getLogger(__name__)


class LinkState(StrEnum):
    DISCONNECTED = "disconnected"  # not started yet
    CONNECTING = "connecting"
    HANDSHAKING = "handshaking"
    READY = "ready"
    BACKOFF = "backoff"  # waiting before the next attempt
    CLOSED = "closed"


class Link:
    """One open connection to a device. Transports raise `AdapterError`s, nothing else."""

    @abstractmethod
    async def send(self, line: str) -> None: ...

    @abstractmethod
    async def receive(self) -> str:
        """The next line from the device (decoded, without its LF)."""

    @abstractmethod
    async def close(self) -> None: ...


@dataclass
class _Command:
    verb: Verb
    args: tuple[str, ...]
    future: asyncio.Future[Reply]
    sent: bool = False


class ProtocolClient(ElevatorAdapter):
    def __init__(
        self, elevator_id: str, floors: tuple[str, ...], *, feedback: bool, options: AdapterOptions
    ) -> None:
        self.elevator_id, self.floors, self.options = elevator_id, floors, options
        self.capabilities = Capabilities(feedback, feedback, options.default_max_hold_s)
        self.link_state = LinkState.DISCONNECTED
        self._hub = StateHub(DeviceState.initial())
        self._queue: asyncio.Queue[_Command] = asyncio.Queue(options.queue_size)
        self._pending: dict[str, asyncio.Future[Reply]] = {}
        self._ids = itertools.count(1)
        self._want_hold = False
        self._hold_sent_at = 0.0
        self._last_tx = 0.0
        self._tries = 0
        self._dead: asyncio.Future[str] | None = None  # resolved to drop the live connection
        self._early_fields: dict[str, str] = {}  # events seen during the handshake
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
            self._supervisor.cancel()
            await asyncio.wait([self._supervisor])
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
            raise DeviceUnavailable(
                f"{self.elevator_id}: device unavailable: {self.state.last_error}"
            )
        command = _Command(verb, args, asyncio.get_running_loop().create_future())
        try:
            self._queue.put_nowait(command)
        except asyncio.QueueFull:
            raise SendQueueFull(
                f"{self.elevator_id}: {self._queue.qsize()} commands waiting"
            ) from None
        timeout = self.options.command_timeout_s
        try:
            reply = await asyncio.wait_for(command.future, timeout)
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
                link = await asyncio.wait_for(self._open_link(), self.options.connect_timeout_s)
            except (AdapterError, TimeoutError) as exc:
                reason = f"connect failed: {exc or type(exc).__name__}"
            else:
                try:
                    reason = await self._run(link)
                except (AdapterError, TimeoutError) as exc:
                    reason = str(exc) or type(exc).__name__
                finally:
                    self._dead = None
                    with contextlib.suppress(AdapterError):
                        await link.close()
                    self._fail_pending(ConnectionLost(f"{self.elevator_id}: {reason}"))
            self._connection_lost(reason)
            self.link_state = LinkState.BACKOFF
            delay = min(self.options.backoff_max_s, self.options.backoff_initial_s * 2**self._tries)
            self._tries += 1
            await asyncio.sleep(delay * (1 + self.options.backoff_jitter * random.uniform(-1, 1)))

    async def _run(self, link: Link) -> str:
        self.link_state = LinkState.HANDSHAKING
        loop = asyncio.get_running_loop()
        greeting = parse_device_line(
            await asyncio.wait_for(link.receive(), self.options.connect_timeout_s)
        )
        if not isinstance(greeting, Hello):
            raise ProtocolError(f"expected HELLO from the device, got {greeting}")
        if PROTOCOL_VERSION not in greeting.versions:
            raise ProtocolError(f"device speaks versions {greeting.versions}, we speak 1")
        self._apply_hello(greeting)
        self._dead = loop.create_future()
        self._early_fields = {}
        tasks = {asyncio.create_task(self._read_loop(link))}
        try:
            ack = await self._exchange(
                link, Verb.HELLO, str(PROTOCOL_VERSION), f"client={self.options.client_name}"
            )
            fields = ack.fields
            if self._want_hold:  # re-assert the hold before anything else
                fields = {**fields, **(await self._exchange(link, Verb.KEEPOPEN)).fields}
                self._hold_sent_at = loop.time()
            await self._exchange(link, Verb.PING)  # a device that greets but hangs stays out
            fields = {**fields, **self._early_fields}
            self.link_state, self._tries = LinkState.READY, 0
            if self._unavailable_timer is not None:
                self._unavailable_timer.cancel()
            self._apply_fields(fields, health=AdapterHealth.CONNECTED, last_error=None)
            tasks |= {
                asyncio.create_task(self._write_loop(link)),
                asyncio.create_task(self._maintain()),
            }
            done, _ = await asyncio.wait({*tasks, self._dead}, return_when=asyncio.FIRST_COMPLETED)
            first = done.pop()
            return first.result() if first is self._dead else str(first.exception() or "link ended")
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    async def _exchange(self, link: Link, verb: Verb, *args: str) -> Reply:
        """A handshake request, sent ahead of the queue."""
        req_id = str(next(self._ids))
        future = self._pending[req_id] = asyncio.get_running_loop().create_future()
        await link.send(format_line(req_id, verb, *args))
        reply = await asyncio.wait_for(future, self.options.command_timeout_s)
        if reply.kind == "ERR":
            raise ProtocolError(f"device refused {verb}: {reply.code} {reply.message}")
        self._last_tx = asyncio.get_running_loop().time()
        return reply

    async def _read_loop(self, link: Link) -> None:
        while True:
            line = await link.receive()
            try:
                message = parse_device_line(line)
            except ValueError as exc:
                raise ProtocolError(f"garbage from the device: {line[:40]!r}") from exc
            if isinstance(message, Event) and self.link_state is LinkState.READY:
                self._apply_fields(message.fields)
            elif isinstance(message, Event):  # during the handshake: applied with its result
                self._early_fields.update(message.fields)
            elif isinstance(message, Reply) and message.id == "*":
                raise ConnectionLost(f"device hung up: {message.code} {message.message}")
            elif isinstance(message, Reply):
                future = self._pending.pop(message.id, None)
                if future is not None and not future.done():
                    future.set_result(message)
                    if self.link_state is LinkState.READY:  # handshake replies: see _run
                        self._apply_fields(message.fields)
            else:
                raise ProtocolError("unexpected HELLO in the middle of a connection")

    async def _write_loop(self, link: Link) -> None:
        loop = asyncio.get_running_loop()
        while True:
            command = await self._queue.get()
            if command.future.done():
                continue  # its caller gave up waiting
            req_id = str(next(self._ids))
            self._pending[req_id] = command.future
            command.sent = True
            await link.send(format_line(req_id, command.verb, *command.args))
            self._last_tx = loop.time()

    async def _maintain(self) -> None:
        """Keepalive, and the renewal of a held door before the device lets it go."""
        loop = asyncio.get_running_loop()
        while True:
            renew_every = self.capabilities.max_hold_s * self.options.hold_renew_fraction
            due = self._last_tx + self.options.keepalive_s
            if self._want_hold:
                due = min(due, self._hold_sent_at + renew_every)
            await asyncio.sleep(max(0.0, due - loop.time()))
            now = loop.time()
            if self._want_hold and now >= self._hold_sent_at + renew_every:
                self._hold_sent_at = now
                await self._request(Verb.KEEPOPEN, internal=True)
            elif now >= self._last_tx + self.options.keepalive_s:
                await self._request(Verb.PING, internal=True)

    # -- state -------------------------------------------------------------------------------
    def _apply_hello(self, hello: Hello) -> None:
        feedback = hello.fields.get("feedback") == "1"
        if feedback != self.capabilities.floor_feedback:
            log.warning(
                "%s: the device says feedback=%s, the site file differs", self.elevator_id, feedback
            )
        try:
            max_hold = float(hello.fields.get("max_hold_s", self.options.default_max_hold_s))
        except ValueError as exc:
            raise ProtocolError(f"bad max_hold_s in HELLO: {hello.fields}") from exc
        self.capabilities = Capabilities(feedback, feedback, max_hold)

    def _apply_fields(self, fields: dict[str, str], **changes: object) -> None:
        if "held" in fields:
            changes["door_held"] = fields["held"] == "1"
        with contextlib.suppress(ValueError):  # KEEPOPEN's ACK: how long this hold lasts
            expires = float(fields.get("expires_s", "nan"))
            if expires > 0:
                self.capabilities = replace(self.capabilities, max_hold_s=expires)
        if self.capabilities.floor_feedback and "floor" in fields:
            floor = fields["floor"]
            changes["floor"] = floor if floor in self.floors else None
        if self.capabilities.door_feedback and "door" in fields:
            door = fields["door"]
            known = door in {d.value for d in DoorFeedback}
            changes["door"] = DoorFeedback(door) if known else DoorFeedback.UNKNOWN
        if self.capabilities.floor_feedback and "lit" in fields:
            changes["pressed_floors"] = frozenset(
                f for f in fields["lit"].split(",") if f in self.floors
            )
        self._hub.update(**changes)

    def _drop(self, reason: str) -> None:
        if self._dead is not None and not self._dead.done():
            self._dead.set_result(reason)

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
            door=DoorFeedback.UNKNOWN,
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
            self._fail_queued(
                DeviceUnavailable(
                    f"{self.elevator_id}: device unavailable: {self.state.last_error}"
                )
            )

    def _fail_pending(self, exc: AdapterError) -> None:
        for future in self._pending.values():
            if not future.done():
                future.set_exception(exc)
        self._pending.clear()

    def _fail_queued(self, exc: AdapterError) -> None:
        while not self._queue.empty():
            command = self._queue.get_nowait()
            if not command.future.done():
                command.future.set_exception(exc)
