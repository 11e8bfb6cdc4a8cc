"""`Stamps`: times kept in one column of one table (a token's last use, a robot's last
heartbeat), noted in memory and written in one statement for them all by `flush`.

Such times are bookkeeping, not state: a fleet would otherwise make every request a database
transaction to keep them. A key is noted at most once per `resolution` (the column is that
precise); `flush` writes what was noted since the last flush, in one transaction, and keeps it
for the next try if the database refuses.
"""

from __future__ import annotations

import asyncio
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import Table, bindparam
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

__all__ = ["Stamps"]


class Stamps:
    def __init__(
        self,
        table: Table,
        column: str,
        writer: async_sessionmaker[AsyncSession],
        *,
        resolution: timedelta,
        flush_s: float = 10.0,
        key_column: str = "id",
    ) -> None:
        self._statement = (
            table.update()
            .where(table.c[key_column] == bindparam("key"))
            .values({column: bindparam("at")})
        )
        self._writer, self._resolution, self.flush_s = writer, resolution, flush_s
        self._noted: dict[Any, datetime] = {}  # the last time noted (or known written) per key
        self._pending: dict[Any, datetime] = {}  # noted, not yet written

    def known(self, key: Any, at: datetime | None) -> None:
        """The time the database already holds for `key` (read elsewhere), if none is noted."""
        if at is not None and key not in self._noted:
            self._noted[key] = at

    def note(self, key: Any, at: datetime) -> bool:
        """Note `at` for `key` unless a time within the resolution is noted; True if noted."""
        last = self._noted.get(key)
        if last is not None and at - last < self._resolution:
            return False
        if len(self._noted) > 100_000:  # bounded: forget the written ones rather than grow
            self._noted = dict(self._pending)
        self._noted[key] = self._pending[key] = at
        return True

    async def run(self) -> None:
        """Flush every `flush_s` seconds until cancelled."""
        while True:
            await asyncio.sleep(self.flush_s)
            await self.flush()

    async def flush(self) -> None:
        """Write the noted times in one transaction (kept for the next try if it fails)."""
        pending, self._pending = self._pending, {}
        if not pending:
            return
        try:
            async with self._writer() as session:
                await session.execute(
                    self._statement, [{"key": k, "at": at} for k, at in pending.items()]
                )
                await session.commit()
        except BaseException:
            self._pending = {**pending, **self._pending}
            raise
