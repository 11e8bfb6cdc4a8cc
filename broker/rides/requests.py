"""`StoredRequests`: the stored ride of a ride request (robot id, client request id), read from
the database only when the rides table may hold it.

A request re-sent with the same client request id gets its ride, live or ended: a live ride is
in memory, an ended one only in the database. So every request whose pair is not live would
read the table first, and nearly every request is a new pair: a query (on PostgreSQL a round
trip, 2 ms under a thousand robots' load) that only a re-send of an ended ride needs.

`PairFilter`, a Bloom filter of every pair the table may hold, answers "not stored" for
nearly all of those; only the rest are read, batched as before (`Gathered`). It is filled from
the table when the engine starts (the arbiter: the only writer of rides in its term) and told
of every pair the engine takes a ride request for, before the ride exists. It never forgets a
pair, so "not stored" is always true; a wrong "maybe" (under 1 % of new pairs) costs the read
that every pair paid before. Until it is filled, every pair is read.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

from sqlalchemy import select
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.batching import Gathered
from broker.core.ride import Ride
from broker.rides.models import RideRow
from broker.rides.service import find_by_requests

__all__ = ["PairFilter", "StoredRequests"]

Pair = tuple[str, str]  # (robot id, client request id)
_LOAD_ROWS = 10_000  # pairs read from the table at a time when the engine starts


class PairFilter:
    """A Bloom filter of pairs that grows: segments of `capacity` pairs each, 10 bits and 7
    hashes a pair (0.8 % false positives a full segment); about 1.3 MB a million pairs."""

    BITS_PER_PAIR, HASHES = 10, 7

    def __init__(self, capacity: int = 1 << 20) -> None:
        if capacity < 1:
            raise ValueError("capacity must be at least 1")
        self._capacity, self._bits = capacity, capacity * self.BITS_PER_PAIR
        self._segments: list[bytearray] = []
        self._count = 0  # pairs added that it did not hold already

    def __len__(self) -> int:
        return self._count

    def add(self, pair: Pair) -> None:
        """Hold `pair`; one it holds already (a re-sent request) changes nothing, so re-sends
        do not fill the segments."""
        found = self._indexes(pair)
        if self._holds(found):
            return
        if self._count == len(self._segments) * self._capacity:
            self._segments.append(bytearray(-(-self._bits // 8)))
        segment = self._segments[-1]
        for i in found:
            segment[i >> 3] |= 1 << (i & 7)
        self._count += 1

    def __contains__(self, pair: object) -> bool:
        return isinstance(pair, tuple) and len(pair) == 2 and self._holds(self._indexes(pair))

    def _holds(self, found: list[int]) -> bool:
        return any(all(s[i >> 3] >> (i & 7) & 1 for i in found) for s in self._segments)

    def _indexes(self, pair: tuple[object, object]) -> list[int]:
        # double hashing (Kirsch and Mitzenmacher): h1 + i h2, one digest per pair
        robot_id, request_id = pair
        digest = hashlib.blake2b(f"{robot_id}\x00{request_id}".encode(), digest_size=16).digest()
        h1 = int.from_bytes(digest[:8], "little")
        h2 = int.from_bytes(digest[8:], "little") | 1
        return [(h1 + i * h2) % self._bits for i in range(self.HASHES)]


class StoredRequests:
    def __init__(self, readers: async_sessionmaker[AsyncSession]) -> None:
        self._readers = readers
        self._lookups: Gathered[Pair, Ride] = Gathered(self._fetch)
        self._may_be_stored = PairFilter()
        self.filled = False  # until `fill` has read the table, every pair is read
        self.reads = 0  # pairs read from the database (the tests check it)

    async def fill(self, session: AsyncSession) -> None:
        """Read every pair the rides table holds (`session` in a transaction: the rows come
        through a server-side cursor, `_LOAD_ROWS` at a time)."""
        pairs = select(RideRow.robot_id, RideRow.client_request_id)
        result = await session.stream(pairs.execution_options(yield_per=_LOAD_ROWS))
        async for rows in result.partitions():
            for robot_id, request_id in rows:
                self._may_be_stored.add((robot_id, request_id))
        self.filled = True

    def taking(self, pair: Pair) -> None:
        """The engine takes a ride request for this pair: the table may hold it from now on."""
        self._may_be_stored.add(pair)

    async def get(self, pair: Pair) -> Ride | None:
        """The stored ride of this pair, if the table holds one."""
        if self.filled and pair not in self._may_be_stored:
            return None
        return await self._lookups.get(pair)

    async def _fetch(self, pairs: Sequence[Pair]) -> dict[Pair, Ride]:
        self.reads += len(pairs)
        async with self._readers() as session:
            return await find_by_requests(session, pairs)
