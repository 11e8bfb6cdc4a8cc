"""A hand-driven TCP client of the emulated device: send bytes, read lines, nothing else.

Every `RawClient` opened is closed after the test (`close_raw_clients`, in conftest.py).
"""

from __future__ import annotations

import asyncio
import contextlib

from elevator_adapters.emulator.runner import Emulator


class RawClient:
    """A hand-driven TCP client: send bytes, read lines, nothing else."""

    opened: list[RawClient] = []  # noqa: RUF012  (closed by conftest.close_raw_clients)

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer
        RawClient.opened.append(self)

    @classmethod
    async def connect(cls, emulator: Emulator) -> RawClient:
        reader, writer = await asyncio.open_connection("127.0.0.1", emulator.port("E1"))
        return cls(reader, writer)

    async def line(self) -> str:
        raw = await asyncio.wait_for(self.reader.readline(), 5)
        return raw.decode().rstrip("\n")

    async def reply_line(self) -> str:
        """The next line that is not an event."""
        while (line := await self.line()).startswith("EVENT"):
            pass
        return line

    async def reply(self, request: str) -> str:
        """Send a request, return the reply (skipping events)."""
        self.writer.write(request.encode() + b"\n")
        await self.writer.drain()
        return await self.reply_line()

    async def closed_by_peer(self) -> bool:
        rest = await asyncio.wait_for(self.reader.read(), 5)
        return self.reader.at_eof() and rest is not None

    async def close(self) -> None:
        self.writer.close()
        with contextlib.suppress(ConnectionError):
            await self.writer.wait_closed()


async def ready_client(emulator: Emulator) -> RawClient:
    client = await RawClient.connect(emulator)
    assert (await client.line()).startswith("HELLO versions=1 device=E1")
    assert (await client.reply("1 HELLO 1")).startswith("1 ACK version=1")
    return client


async def still_serves(emulator: Emulator) -> None:
    client = await ready_client(emulator)
    assert await client.reply("9 PING") == "9 PONG"
    await client.close()
