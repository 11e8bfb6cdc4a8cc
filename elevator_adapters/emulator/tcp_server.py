"""The button device's TCP server: one per emulated car, any number of bad clients survived.

Each connection gets a `DeviceSession`, a bounded outgoing queue and a writer task. Lines are
read with a hard limit of `MAX_LINE_BYTES`: a longer line is answered ``* ERR LINE_TOO_LONG``
and the connection closed. A client that reads too slowly (its queue fills) is cut off. When a
connection ends, for whatever reason, the device releases that session's hold.
"""

from __future__ import annotations

import asyncio
import contextlib

from elevator_adapters.emulator.device import Device, DeviceSession
from elevator_adapters.protocol import MAX_LINE_BYTES, ErrorCode

__all__ = ["DeviceServer"]

_OUT_QUEUE = 64  # lines waiting for a client before it is considered stuck
_FLUSH_S = 1.0


class _Connection:
    def __init__(self, writer: asyncio.StreamWriter) -> None:
        self.writer = writer
        self.out: asyncio.Queue[str | None] = asyncio.Queue(maxsize=_OUT_QUEUE + 1)
        self.closing = False
        self.closed = asyncio.Event()  # set with `closing`: wakes a reader delaying its reply

    def send(self, line: str) -> None:
        if self.closing:
            return
        if self.out.qsize() >= _OUT_QUEUE:
            self.abort()
            return
        self.out.put_nowait(line)

    def finish(self) -> None:
        """Close after the queued lines are written."""
        if not self.closing:
            self.closing = True
            self.closed.set()
            self.out.put_nowait(None)

    def abort(self) -> None:
        if not self.closing:
            self.closing = True
            self.closed.set()
            self.out.put_nowait(None)  # there is always room for it: see send()
        self.writer.transport.abort()

    async def write_loop(self) -> None:
        try:
            while (line := await self.out.get()) is not None:
                self.writer.write(line.encode("ascii") + b"\n")
                await self.writer.drain()
        except (ConnectionError, OSError):
            pass
        finally:
            self.writer.close()


class DeviceServer:
    """Serves `device` on ``host:port`` (port 0: a free one, see `port`)."""

    def __init__(self, device: Device, host: str, port: int) -> None:
        self.device = device
        self.host, self._port = host, port
        self._server: asyncio.Server | None = None
        self._connections: dict[DeviceSession, _Connection] = {}
        self._handlers: set[asyncio.Task[None]] = set()

    @property
    def port(self) -> int:
        if self._server is None or not self._server.sockets:
            return self._port
        return int(self._server.sockets[0].getsockname()[1])

    async def start(self) -> None:
        """Listen (again, after `aclose`: on the same port, as a restarted device would)."""
        self._server = await asyncio.start_server(
            self._serve, self.host, self._port, limit=MAX_LINE_BYTES
        )
        self._port = self.port

    def hang_up(self, session: DeviceSession) -> None:
        if (conn := self._connections.get(session)) is not None:
            conn.finish()

    def drop_all(self) -> None:
        """Cut every connection at once, as a device losing power would."""
        for conn in list(self._connections.values()):
            conn.abort()

    async def aclose(self) -> None:
        if self._server is not None:
            self._server.close()
        for conn in list(self._connections.values()):
            conn.abort()
        if self._handlers:  # aborted connections end their handlers; cancel only stragglers
            _, late = await asyncio.wait(set(self._handlers), timeout=2 * _FLUSH_S)
            for task in late:
                task.cancel()
        if self._server is not None:
            await self._server.wait_closed()
            self._server = None

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._handlers.add(task)
        conn = _Connection(writer)
        writing = asyncio.create_task(conn.write_loop())
        session = self.device.open_session(conn.send)
        try:
            if session is not None:
                self._connections[session] = conn
                await self._read_loop(reader, conn, session)
        finally:
            if session is not None:
                self._connections.pop(session, None)
                self.device.close_session(session)
            conn.finish()
            with contextlib.suppress(asyncio.TimeoutError, asyncio.CancelledError):
                await asyncio.wait_for(writing, _FLUSH_S)
            writer.transport.abort()
            self._handlers.discard(task)

    async def _read_loop(
        self, reader: asyncio.StreamReader, conn: _Connection, session: DeviceSession
    ) -> None:
        while not conn.closing:
            try:
                raw = await reader.readuntil(b"\n")
            except asyncio.LimitOverrunError:
                conn.send(
                    f"* ERR {ErrorCode.LINE_TOO_LONG} a line is at most {MAX_LINE_BYTES} bytes"
                )
                return
            except (asyncio.IncompleteReadError, ConnectionError, OSError):
                return
            if self.device.options.ack_delay_s > 0:  # a slow device, unless it is cut off
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(conn.closed.wait(), self.device.options.ack_delay_s)
                if conn.closing:
                    return
            reply, fatal = self.device.handle(session, raw)
            conn.send(reply)
            self.device.emit_event()
            if fatal:
                return
