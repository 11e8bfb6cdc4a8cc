"""`Authenticator`: who a bearer token is, without a database round trip per request.

A fleet sends a request per robot every second or so: reading the token's row on each, and
writing its ``last_used_at``, would make every request a database transaction. Here:
- a token's principal is looked up once and cached for `keep_s` seconds (an unknown token is
  looked up on every use: a new token works at once); the tokens asked for together share
  one query (`Gathered`: a thousand robots reconnecting after a restart make a few queries);
  a token this process issues (a robot registered over the API) is cached as it is issued;
- revocations reach the cache by one query for every cached token together: every
  `revoked_within_s` / 5 seconds, `run` reads the revoked credentials and forgets them; a cached
  principal is trusted only while what is known of it (its lookup, or the last sweep that
  started after) is at most `revoked_within_s` old. So a token revoked from the command line
  is refused within `revoked_within_s` by every broker process, with one query per sweep
  instead of one per token. When the sweeps fall behind (a slow database), the requests that
  find their token untrusted share one sweep rather than each looking its token up; with the
  database unreachable nothing is trusted past `revoked_within_s`;
- ``last_used_at`` is bookkeeping: uses are noted in memory and written in one transaction
  every `flush_s` seconds (at most once a minute per credential, as before), by `run`.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Sequence

from sqlalchemy import Table, select
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.auth.exceptions import InvalidToken
from broker.auth.models import CredentialRow
from broker.auth.service import LAST_USED_RESOLUTION, Principal, lookup_hashes, token_key
from broker.batching import Gathered
from broker.bookkeeping import Stamps
from broker.db import utcnow

__all__ = ["Authenticator"]


class Authenticator:
    def __init__(
        self,
        sessionmaker: async_sessionmaker[AsyncSession],
        *,
        writer: async_sessionmaker[AsyncSession] | None = None,
        revoked_within_s: float = 5.0,
        keep_s: float = 600.0,
        flush_s: float = 10.0,
    ) -> None:
        self._sessionmaker = sessionmaker  # the lookups and the sweeps
        self._writer = writer or sessionmaker  # the batched last-used writes
        self._revoked_within_s, self._keep_s, self._flush_s = revoked_within_s, keep_s, flush_s
        # token hash -> (principal, monotonic time of its lookup)
        self._cache: dict[str, tuple[Principal, float]] = {}
        self._swept_at = float("-inf")  # when the last successful sweep started (monotonic)
        table: Table = CredentialRow.__table__  # type: ignore[assignment]
        self.uses = Stamps(
            table, "last_used_at", self._writer, resolution=LAST_USED_RESOLUTION, flush_s=flush_s
        )
        self._lookups = Gathered(self._lookup)
        self.lookups = 0  # queries for tokens not cached
        self._sweeping: asyncio.Future[None] | None = None

    async def principal(self, token: str) -> Principal:
        """The principal of `token`; `InvalidToken` if it is unknown or revoked."""
        key = token_key(token)
        cached = self._cache.get(key)
        if cached is not None and not self._trusted(cached[1]):
            await self._sweep_once()  # late (a slow database): one sweep for every waiter
            cached = self._cache.get(key)
        if cached is None or not self._trusted(cached[1]):
            cached = await self._fetch(key)
        principal = cached[0]
        self.uses.note(principal.credential_id, utcnow())
        return principal

    def learn(self, token: str, principal: Principal) -> None:
        """A token this process just issued (and committed): known at once, as if looked up
        now, so that a robot registered here is not looked up on its first request."""
        self._remember(token_key(token), principal, time.monotonic())

    def _remember(self, key: str, principal: Principal, started: float) -> tuple[Principal, float]:
        if len(self._cache) >= 100_000:  # bounded: forget everything, not grow
            self._cache.clear()
        self._cache[key] = (principal, started)
        return principal, started

    def _trusted(self, fetched: float) -> bool:
        now = time.monotonic()
        known = max(fetched, self._swept_at) if fetched > now - self._keep_s else float("-inf")
        return known >= now - self._revoked_within_s

    async def _fetch(self, key: str) -> tuple[Principal, float]:
        found = await self._lookups.get(key)
        if found is None:
            raise InvalidToken("invalid token")
        if isinstance(found, InvalidToken):
            raise found
        return found

    async def _lookup(
        self, keys: Sequence[str]
    ) -> dict[str, tuple[Principal, float] | InvalidToken]:
        """The tokens of `keys` in one query, cached (what the rows say is true from the
        query's start on)."""
        started = time.monotonic()
        self.lookups += 1
        async with self._sessionmaker() as session:
            found = await lookup_hashes(session, keys)
        fetched: dict[str, tuple[Principal, float] | InvalidToken] = {}
        for key, answer in found.items():
            if isinstance(answer, InvalidToken):
                fetched[key] = answer
                continue
            principal, last_used = answer
            self.uses.known(principal.credential_id, last_used)
            fetched[key] = self._remember(key, principal, started)
        return fetched

    async def _sweep_once(self) -> None:
        """`sweep`, shared by the requests that wait for it together."""
        if self._sweeping is None:
            self._sweeping = asyncio.ensure_future(self.sweep())

            def done(future: asyncio.Future[None]) -> None:
                self._sweeping = None
                if not future.cancelled():
                    future.exception()  # retrieved: a failed sweep leaves the lookups to it

            self._sweeping.add_done_callback(done)
        with contextlib.suppress(Exception):
            await asyncio.shield(self._sweeping)

    async def sweep(self) -> None:
        """Forget the cached principals of revoked credentials (one query for them all)."""
        started = time.monotonic()
        async with self._sessionmaker() as session:
            revoked = set(
                await session.scalars(
                    select(CredentialRow.token_hash).where(CredentialRow.revoked_at.is_not(None))
                )
            )
        for key in revoked & self._cache.keys():
            del self._cache[key]
        self._swept_at = max(self._swept_at, started)

    async def run(self) -> None:
        """Sweep every `revoked_within_s` / 5 seconds and flush every `flush_s` seconds."""
        period = self._revoked_within_s / 5
        flushed = time.monotonic()
        while True:
            await self.sweep()
            if time.monotonic() - flushed >= self._flush_s:
                flushed = time.monotonic()
                await self.flush()
            await asyncio.sleep(period)

    async def flush(self) -> None:
        """Write the noted uses (`Stamps.flush`)."""
        await self.uses.flush()
