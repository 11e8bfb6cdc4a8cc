"""`Gathered`: lookups asked for together share one query, and each waiter gets its own answer
or the query's failure."""

from __future__ import annotations

import asyncio
from collections.abc import Sequence

import pytest

from broker.batching import Gathered


class Table:
    def __init__(self, *, fail_first: bool = False) -> None:
        self.queries: list[list[int]] = []
        self.release = asyncio.Event()
        self._fail = fail_first

    async def fetch(self, keys: Sequence[int]) -> dict[int, str]:
        self.queries.append(list(keys))
        await self.release.wait()
        if self._fail:
            self._fail = False
            raise ConnectionError("the database went away")
        return {k: f"row{k}" for k in keys if k % 2 == 0}  # odd keys are not found


async def test_a_burst_makes_two_queries_and_every_waiter_gets_its_row() -> None:
    table = Table()
    gathered = Gathered(table.fetch)
    first = asyncio.ensure_future(gathered.get(0))
    await asyncio.sleep(0)  # the first query starts with key 0 alone
    rest = [asyncio.ensure_future(gathered.get(k)) for k in range(1, 50)]
    again = asyncio.ensure_future(gathered.get(0))  # already asked for: no second look-up
    await asyncio.sleep(0)
    table.release.set()
    answers = await asyncio.gather(first, *rest, again)
    assert table.queries == [[0], list(range(1, 50))]
    assert answers == [f"row{k}" if k % 2 == 0 else None for k in range(50)] + ["row0"]


async def test_a_query_asks_for_at_most_most_keys() -> None:
    table = Table()
    table.release.set()
    gathered = Gathered(table.fetch, most=10)
    answers = await asyncio.gather(*(gathered.get(k) for k in range(25)))
    assert [len(q) for q in table.queries] == [10, 10, 5]
    assert answers == [f"row{k}" if k % 2 == 0 else None for k in range(25)]


async def test_a_failed_query_fails_its_waiters_only_and_the_next_one_works() -> None:
    table = Table(fail_first=True)
    gathered = Gathered(table.fetch)
    failing = [asyncio.ensure_future(gathered.get(k)) for k in (0, 1)]
    await asyncio.sleep(0)
    later = asyncio.ensure_future(gathered.get(2))  # waits for the next query
    await asyncio.sleep(0)
    table.release.set()
    for waiter in failing:
        with pytest.raises(ConnectionError, match="went away"):
            await waiter
    assert await later == "row2"
    assert await gathered.get(4) == "row4"  # and the next burst starts a query again


async def test_a_waiter_that_gives_up_leaves_the_others_their_answer() -> None:
    table = Table()
    gathered = Gathered(table.fetch)
    impatient = asyncio.ensure_future(gathered.get(0))
    patient = asyncio.ensure_future(gathered.get(0))
    await asyncio.sleep(0)
    impatient.cancel()
    table.release.set()
    assert await patient == "row0"
    assert impatient.cancelled()


def test_most_must_be_positive() -> None:
    with pytest.raises(ValueError, match="at least 1"):
        Gathered(Table().fetch, most=0)
