"""The button device's TCP server: one per emulated car, any number of bad clients survived.

Each connection is a `_Connection` (an `asyncio.Protocol`) with a worker task that answers its
lines in order. The limits are those of docs/device-protocol.md, section 13:

- **Back-pressure, both ways.** The device stops reading a connection while more than
  `_INPUT_PAUSE` bytes of its requests wait, and answers the next request only once the
  replies before it are on their way (the write buffer is below `_OUTPUT_PAUSE`): a client may
  pipeline any number of requests, it is answered as fast as it reads.
- **A slow reader is cut off.** Events are not back-pressured (other sessions cause them); a
  client leaving more than `MAX_UNREAD_BYTES` unread is aborted at once. A connection the
  device hangs up on (fatal error, idle timeout, eviction) flushes for at most `FLUSH_S`, then
  is aborted; it is forgotten when the transport reports it lost, whatever the client does.
- **Admission**: `Device.open_session` (stale sessions make room); a newcomer that still finds
  no room waits `DeviceOptions.admit_wait_s` for a session to end (a client's previous
  connection whose close is still on its way), then is refused ``TOO_MANY_CLIENTS``.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket

from elevator_adapters.emulator.device import Device, DeviceSession
from elevator_adapters.protocol import MAX_LINE_BYTES

__all__ = ["FLUSH_S", "MAX_UNREAD_BYTES", "DeviceServer"]

MAX_UNREAD_BYTES = 64 * 1024  # output a client may leave unread (beyond the socket's buffer)
FLUSH_S = 1.0  # a connection being closed gets this long to take its last lines
_INPUT_PAUSE = 4 * MAX_LINE_BYTES  # unanswered input bytes before the device stops reading
_OUTPUT_PAUSE = 8 * 1024  # replies wait while more than this is unsent
_SOCKET_BUFFER = 16 * 1024  # SO_SNDBUF: a small device, a small kernel buffer


class _Connection(asyncio.Protocol):
    def __init__(self, server: DeviceServer) -> None:
        self.server, self.device = server, server.device
        self.transport: asyncio.Transport | None = None
        self.session: DeviceSession | None = None
        self.inbox = bytearray()  # received, not yet answered
        self.eof = False  # the client closed its side
        self.closing = False  # no more requests are answered
        self.lost = False  # the transport is gone: nothing may touch it any more
        self.wake = asyncio.Event()  # input, writability or closing: the worker looks again
        self.writable = True
        self._paused = False
        self._deadline: asyncio.TimerHandle | None = None

    # -- asyncio.Protocol --------------------------------------------------------------------
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport
        sock = transport.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, _SOCKET_BUFFER)
        transport.set_write_buffer_limits(high=_OUTPUT_PAUSE)
        self.server._arrived(self)

    def data_received(self, data: bytes) -> None:
        if self.closing:
            return
        if self.session is not None:
            self.session.last_rx = self.device.clock()  # idle counts from the last byte
        self.inbox += data
        if len(self.inbox) > _INPUT_PAUSE and self.transport is not None and not self._paused:
            self._paused = True
            self.transport.pause_reading()
        self.wake.set()

    def eof_received(self) -> bool:
        self.eof = True  # its complete lines are still answered, then the connection closes
        self.wake.set()
        return True

    def connection_lost(self, exc: Exception | None) -> None:
        self.lost = self.closing = True
        if self._deadline is not None:
            self._deadline.cancel()
        self._end_session()
        self.wake.set()
        self.server._forget(self)

    def pause_writing(self) -> None:
        self.writable = False

    def resume_writing(self) -> None:
        self.writable = True
        self.wake.set()

    # -- what the device does with it --------------------------------------------------------
    def send(self, line: str) -> None:
        """One line to the client, at once; a client this far behind is cut off."""
        if self.closing or self.transport is None:
            return
        if self.transport.is_closing():  # failed: connection_lost is on its way
            self.closing = True
            self.wake.set()
            return
        self.transport.write(line.encode("ascii") + b"\n")
        if self.transport.get_write_buffer_size() > MAX_UNREAD_BYTES:
            self.closing = True  # (not now: the device may be sending this event to all)
            asyncio.get_running_loop().call_soon(self.abort)

    def finish(self) -> None:
        """Answer nothing more; flush what is written (for `FLUSH_S` at most), then close."""
        if self.closing:
            return
        self.closing = True
        self._end_session()
        self.wake.set()
        assert self.transport is not None
        self.transport.close()  # closes once flushed ...
        loop = asyncio.get_running_loop()
        self._deadline = loop.call_later(FLUSH_S, self.abort)  # ... or not, then this

    def abort(self) -> None:
        """Cut the connection now; unsent lines are lost."""
        self.closing = True
        self._end_session()
        self.wake.set()
        if not self.lost and self.transport is not None:
            self.transport.abort()  # (never after connection_lost: the transport is dead)

    def _end_session(self) -> None:
        if self.session is not None:
            session, self.session = self.session, None
            self.server._session_ended(session)

    # -- the worker: requests answered in order ----------------------------------------------
    def _next_line(self) -> bytes | None:
        end = self.inbox.find(b"\n")
        if end < 0 and len(self.inbox) < MAX_LINE_BYTES:
            return None
        if end < 0 or end >= MAX_LINE_BYTES:  # too long: `Device.handle` says so
            return bytes(self.inbox[: MAX_LINE_BYTES + 1])
        line = bytes(self.inbox[: end + 1])
        del self.inbox[: end + 1]
        if self._paused and len(self.inbox) <= _INPUT_PAUSE // 2 and self.transport is not None:
            self._paused = False
            self.transport.resume_reading()
        return line

    async def work(self) -> None:
        while not self.closing:
            raw = self._next_line() if self.writable else None
            if raw is None:
                if self.eof and self.writable:
                    self.finish()
                    return
                self.wake.clear()
                await self.wake.wait()
                continue
            if (delay := self.device.options.ack_delay_s) > 0:  # a slow device, unless cut off
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._until_closing(), delay)
            if self.closing or self.session is None:
                return
            reply, fatal = self.device.handle(self.session, raw)
            self.send(reply)
            self.device.emit_event()
            if fatal:
                self.finish()

    async def _until_closing(self) -> None:
        while not self.closing:
            self.wake.clear()
            await self.wake.wait()


class DeviceServer:
    """Serves `device` on ``host:port`` (port 0: a free one, see `port`)."""

    def __init__(self, device: Device, host: str, port: int) -> None:
        self.device = device
        self.host, self._port = host, port
        self._server: asyncio.Server | None = None
        self._connections: set[_Connection] = set()
        self._waiting: dict[_Connection, asyncio.TimerHandle] = {}  # for a free slot
        self._workers: set[asyncio.Task[None]] = set()

    @property
    def port(self) -> int:
        if self._server is None or not self._server.sockets:
            return self._port
        return int(self._server.sockets[0].getsockname()[1])

    @property
    def connections(self) -> int:
        """Open TCP connections (sessions, connections waiting for a slot, closing ones)."""
        return len(self._connections)

    async def start(self) -> None:
        """Listen (again, after `aclose`: on the same port, as a restarted device would)."""
        loop = asyncio.get_running_loop()
        self._server = await loop.create_server(lambda: _Connection(self), self.host, self._port)
        self._port = self.port

    def hang_up(self, session: DeviceSession) -> None:
        for conn in list(self._connections):
            if conn.session is session:
                conn.finish()

    def drop_all(self) -> None:
        """Cut every connection at once, as a device losing power would."""
        for conn in list(self._connections):
            conn.abort()

    async def aclose(self) -> None:
        if self._server is not None:
            self._server.close()
        self.drop_all()
        if self._workers:  # aborted connections end their workers; cancel only stragglers
            _, late = await asyncio.wait(set(self._workers), timeout=2 * FLUSH_S)
            for task in late:
                task.cancel()
            await asyncio.gather(*late, return_exceptions=True)
        if self._server is not None:
            await self._server.wait_closed()
            self._server = None

    # -- admission ---------------------------------------------------------------------------
    def _arrived(self, conn: _Connection) -> None:
        self._connections.add(conn)
        if not self._admit(conn):
            loop = asyncio.get_running_loop()
            self._waiting[conn] = loop.call_later(
                self.device.options.admit_wait_s, self._refuse, conn
            )

    def _admit(self, conn: _Connection) -> bool:
        session = self.device.open_session(conn.send, hang_up=conn.finish)
        if session is None:
            return False
        conn.session = session
        worker = asyncio.get_running_loop().create_task(conn.work(), name="device-connection")
        self._workers.add(worker)
        worker.add_done_callback(self._workers.discard)
        return True

    def _refuse(self, conn: _Connection) -> None:
        self._waiting.pop(conn, None)
        conn.send(self.device.refusal())
        conn.finish()

    def _session_ended(self, session: DeviceSession) -> None:
        self.device.close_session(session)
        if self._waiting:  # later: the newcomer that evicted it takes the slot first
            asyncio.get_running_loop().call_soon(self._admit_waiting)

    def _admit_waiting(self) -> None:
        for conn in list(self._waiting):
            if not (conn.closing or self._admit(conn)):
                return
            if (timer := self._waiting.pop(conn, None)) is not None:
                timer.cancel()

    def _forget(self, conn: _Connection) -> None:
        self._connections.discard(conn)
        if (timer := self._waiting.pop(conn, None)) is not None:
            timer.cancel()
