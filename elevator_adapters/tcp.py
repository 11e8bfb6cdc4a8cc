"""`TcpAdapter`: the button device over TCP, one line per message (``docs/device-protocol.md``).

All the protocol logic is in `elevator_adapters.client.ProtocolClient`; this module only opens
the stream and maps socket errors, once, into the adapter's exception tree.
"""

from __future__ import annotations

import asyncio
import contextlib

from elevator_adapters.base import AdapterOptions
from elevator_adapters.client import ProtocolClient
from elevator_adapters.exceptions import ConnectionLost, DeviceUnavailable, ProtocolError
from elevator_adapters.link import Link
from elevator_adapters.protocol import MAX_LINE_BYTES, LineError, decode_line

__all__ = ["TcpAdapter"]


class _TcpLink(Link):
    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._reader, self._writer = reader, writer

    async def send(self, line: str) -> None:
        try:
            self._writer.write(line.encode("ascii") + b"\n")
            await self._writer.drain()
        except (ConnectionError, OSError) as exc:
            raise ConnectionLost(f"send failed: {exc}") from exc

    async def receive(self) -> str:
        try:
            raw = await self._reader.readuntil(b"\n")
            return decode_line(raw)
        except asyncio.IncompleteReadError as exc:
            raise ConnectionLost("the device closed the connection") from exc
        except asyncio.LimitOverrunError as exc:
            raise ProtocolError(f"the device sent a line over {MAX_LINE_BYTES} bytes") from exc
        except LineError as exc:
            raise ProtocolError(f"the device sent a bad line: {exc}") from exc
        except (ConnectionError, OSError) as exc:
            raise ConnectionLost(f"receive failed: {exc}") from exc

    async def close(self) -> None:
        self._writer.transport.abort()
        with contextlib.suppress(ConnectionError, OSError):
            await self._writer.wait_closed()


class TcpAdapter(ProtocolClient):
    """The paper's add-on IoT button device (Rubies et al. 2023) at ``host:port``."""

    def __init__(
        self,
        elevator_id: str,
        host: str,
        port: int,
        floors: tuple[str, ...],
        *,
        feedback: bool = False,
        options: AdapterOptions | None = None,
    ) -> None:
        super().__init__(
            elevator_id, floors, feedback=feedback, options=options or AdapterOptions()
        )
        self.host, self.port = host, port

    async def _open_link(self) -> Link:
        try:
            reader, writer = await asyncio.open_connection(
                self.host, self.port, limit=MAX_LINE_BYTES
            )
        except OSError as exc:
            raise DeviceUnavailable(f"cannot connect to {self.host}:{self.port}: {exc}") from exc
        return _TcpLink(reader, writer)
