"""`Authenticator`: who a bearer token is, without a database round trip per request.

A fleet sends a request per robot every second or so: reading the token's row on each, and
writing its ``last_used_at``, would make every request a database transaction. Here:
- a token's principal is cached for `cache_s` seconds (so a token revoked from the command line
  is refused within that time, by every broker process);
- ``last_used_at`` is bookkeeping: uses are noted in memory and written in one transaction
  every `flush_s` seconds (at most once a minute per credential, as before), by `run`.
"""

from __future__ import annotations

import asyncio
import time
from datetime import datetime
from typing import Any

from sqlalchemy import Table, bindparam
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.auth.models import CredentialRow
from broker.auth.service import LAST_USED_RESOLUTION, Principal, hash_token, lookup
from broker.db import utcnow

__all__ = ["Authenticator"]


class Authenticator:
    def __init__(
        self,
        sessionmaker: async_sessionmaker[AsyncSession],
        *,
        writer: async_sessionmaker[AsyncSession] | None = None,
        cache_s: float = 5.0,
        flush_s: float = 10.0,
    ) -> None:
        self._sessionmaker = sessionmaker  # the lookups
        self._writer = writer or sessionmaker  # the batched last-used writes
        self._cache_s, self._flush_s = cache_s, flush_s
        # token hash -> (principal, when its last use was written or noted, monotonic expiry)
        self._cache: dict[str, tuple[Principal, datetime | None, float]] = {}
        self._used: dict[int, datetime] = {}  # credential id -> last use not yet written
        self._lookups: dict[str, asyncio.Future[tuple[Principal, datetime | None, float]]] = {}

    async def principal(self, token: str) -> Principal:
        """The principal of `token`; `InvalidToken` if it is unknown or revoked."""
        key = hash_token(token)
        cached = self._cache.get(key)
        if cached is None or cached[2] <= time.monotonic():
            cached = await self._fetch(key, token)
        principal, last_used, expiry = cached
        at = utcnow()
        if last_used is None or at - last_used >= LAST_USED_RESOLUTION:
            self._used[principal.credential_id] = at
            self._cache[key] = (principal, at, expiry)
        return principal

    async def _fetch(self, key: str, token: str) -> tuple[Principal, datetime | None, float]:
        """One lookup per token at a time: the requests that miss together share it (fifty
        requests with one token after its cache entry ended make one query, not fifty)."""
        pending = self._lookups.get(key)
        if pending is None:
            pending = asyncio.ensure_future(self._lookup(key, token))
            self._lookups[key] = pending
            pending.add_done_callback(lambda done: self._lookup_done(key, done))
        return await asyncio.shield(pending)

    def _lookup_done(self, key: str, done: asyncio.Future[Any]) -> None:
        self._lookups.pop(key, None)
        if not done.cancelled():
            done.exception()  # retrieved here: a waiter that gave up leaves it to nobody

    async def _lookup(self, key: str, token: str) -> tuple[Principal, datetime | None, float]:
        async with self._sessionmaker() as session:
            principal, last_used = await lookup(session, token=token)
        cached = (principal, last_used, time.monotonic() + self._cache_s)
        if len(self._cache) > 100_000:  # bounded: forget everything rather than grow
            self._cache.clear()
        self._cache[key] = cached
        return cached

    async def run(self) -> None:
        while True:
            await asyncio.sleep(self._flush_s)
            await self.flush()

    async def flush(self) -> None:
        """Write the noted uses in one transaction (kept for the next try if it fails)."""
        used, self._used = self._used, {}
        if not used:
            return
        try:
            table: Table = CredentialRow.__table__  # type: ignore[assignment]
            async with self._writer() as session:
                await session.execute(
                    table.update()
                    .where(table.c.id == bindparam("credential"))
                    .values(last_used_at=bindparam("at")),
                    [{"credential": c, "at": at} for c, at in used.items()],
                )
                await session.commit()
        except BaseException:
            self._used = {**used, **self._used}
            raise
