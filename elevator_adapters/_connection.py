"""One live connection of the protocol client: requests matched to replies, and events.

A `Connection` lives from the device's greeting to the link's end. The client creates one per
link; `dead` resolves (with the reason) when the client decides to drop it, and `read_loop`
ends with an `AdapterError` when the device breaks the protocol or hangs up.
"""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import Callable
from dataclasses import dataclass

from elevator_adapters.exceptions import (
    AdapterError,
    CommandTimeout,
    ConnectionLost,
    ProtocolError,
)
from elevator_adapters.link import Link
from elevator_adapters.protocol import Event, Reply, Verb, format_line, parse_device_line

__all__ = ["Command", "Connection"]


@dataclass
class Command:
    verb: Verb
    args: tuple[str, ...]
    future: asyncio.Future[Reply]
    sent: bool = False


class Connection:
    def __init__(
        self,
        link: Link,
        ids: itertools.count[int],
        on_fields: Callable[[dict[str, str]], None],
        timeout_s: float,
    ) -> None:
        loop = asyncio.get_running_loop()
        self.link, self._ids, self._on_fields, self._timeout_s = link, ids, on_fields, timeout_s
        self.ready = False  # set by the client once the handshake is done
        self.dead: asyncio.Future[str] = loop.create_future()
        self.early_fields: dict[str, str] = {}  # events seen during the handshake
        self.last_tx = loop.time()
        self._pending: dict[str, asyncio.Future[Reply]] = {}

    def drop(self, reason: str) -> None:
        if not self.dead.done():
            self.dead.set_result(reason)

    def fail_pending(self, exc: AdapterError) -> None:
        for future in self._pending.values():
            if not future.done():
                future.set_exception(exc)
        self._pending.clear()

    async def _send(self, verb: Verb, args: tuple[str, ...], future: asyncio.Future[Reply]) -> None:
        req_id = str(next(self._ids))
        self._pending[req_id] = future
        await self.link.send(format_line(req_id, verb, *args))
        self.last_tx = asyncio.get_running_loop().time()

    async def exchange(self, verb: Verb, *args: str) -> Reply:
        """A handshake request, sent ahead of the queue; refusals are protocol errors."""
        future: asyncio.Future[Reply] = asyncio.get_running_loop().create_future()
        await self._send(verb, args, future)
        try:
            async with asyncio.timeout(self._timeout_s):
                reply = await future
        except TimeoutError as exc:
            raise CommandTimeout(f"no reply to {verb} within {self._timeout_s:g} s") from exc
        if reply.kind == "ERR":
            raise ProtocolError(f"device refused {verb}: {reply.code} {reply.message}")
        return reply

    async def write_loop(self, queue: asyncio.Queue[Command]) -> None:
        while True:
            command = await queue.get()
            if not command.future.done():  # else its caller gave up waiting
                command.sent = True
                await self._send(command.verb, command.args, command.future)

    async def read_loop(self) -> None:
        while True:
            line = await self.link.receive()
            try:
                message = parse_device_line(line)
            except ValueError as exc:
                raise ProtocolError(f"garbage from the device: {line[:40]!r}") from exc
            if isinstance(message, Event) and self.ready:
                self._on_fields(message.fields)
            elif isinstance(message, Event):  # during the handshake: applied with its result
                self.early_fields.update(message.fields)
            elif isinstance(message, Reply) and message.id == "*":
                raise ConnectionLost(f"device hung up: {message.code} {message.message}")
            elif isinstance(message, Reply):
                future = self._pending.pop(message.id, None)
                if future is not None and not future.done():
                    future.set_result(message)
                    if self.ready:  # handshake replies are applied by the client, at once
                        self._on_fields(message.fields)
            else:
                raise ProtocolError("unexpected HELLO in the middle of a connection")
