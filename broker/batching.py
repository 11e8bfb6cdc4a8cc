"""`Gathered`: lookups by key that share their queries.

A fleet's robots ask at the same moments (a shift starts, the broker restarts): fifty requests
that each read one row make fifty transactions, each with its round trips and its share of the
connection pool. Here a lookup joins the next query: the first key asked for starts one at
once, and the keys asked for while it runs wait for the one after, which asks for them all (at
most `most` keys a query). A key already on its way is not asked for twice. So a lone request
pays one query, as before, and a burst of N pays about N / `most` + 1.
"""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import Awaitable, Callable, Hashable, Mapping, Sequence
from typing import Any, Generic, TypeVar

__all__ = ["Gathered"]

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class Gathered(Generic[K, V]):
    def __init__(
        self, fetch: Callable[[Sequence[K]], Awaitable[Mapping[K, V]]], *, most: int = 500
    ) -> None:
        if most < 1:
            raise ValueError("most must be at least 1")
        self._fetch, self._most = fetch, most
        self._waiting: dict[K, asyncio.Future[V | None]] = {}  # for the next query
        self._asked: dict[K, asyncio.Future[V | None]] = {}  # in the query running now
        self._running: asyncio.Task[None] | None = None

    async def get(self, key: K) -> V | None:
        """What `fetch` found for `key` (None if it found nothing); its exception if it
        failed."""
        future = self._asked.get(key) or self._waiting.get(key)
        if future is None:
            future = asyncio.get_running_loop().create_future()
            future.add_done_callback(_retrieve)
            self._waiting[key] = future
            if self._running is None:
                self._running = asyncio.ensure_future(self._drain())
        return await asyncio.shield(future)  # one waiter giving up cancels nobody else's

    async def _drain(self) -> None:
        try:
            while self._waiting:
                keys = list(itertools.islice(self._waiting, self._most))
                self._asked = {key: self._waiting.pop(key) for key in keys}
                try:
                    found = await self._fetch(keys)
                except Exception as error:  # each waiter of the query gets it
                    for future in self._asked.values():
                        future.set_exception(error)
                else:
                    for key, future in self._asked.items():
                        future.set_result(found.get(key))
                self._asked = {}
        finally:  # cancelled (the broker stops): nobody waits forever
            for future in itertools.chain(self._asked.values(), self._waiting.values()):
                future.cancel()
            self._asked, self._waiting, self._running = {}, {}, None


def _retrieve(future: asyncio.Future[Any]) -> None:
    """Mark a failure as seen: its waiters may all have given up."""
    if not future.cancelled():
        future.exception()
