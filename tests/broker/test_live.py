"""Both live stores keep and return the same views; the Redis one through the real server."""

from __future__ import annotations

import uuid

import pytest

from broker.live import MemoryStore, RedisStore


@pytest.fixture(params=["memory", pytest.param("redis", marks=pytest.mark.redis)])
async def store(request):
    if request.param == "memory":
        store = MemoryStore()
    else:
        prefix = f"test-{uuid.uuid4().hex[:8]}"
        store = RedisStore("redis://127.0.0.1:6379/0", prefix=prefix)
    try:
        yield store
    finally:
        await store.clear()
        await store.aclose()


async def test_a_car_view_is_kept_and_replaced(store) -> None:
    assert await store.car("E1") is None
    assert await store.cars() == {}
    await store.put_cars(
        {
            "E1": {"id": "E1", "mode": "normal", "floor": {"value": "2"}},
            "E2": {"id": "E2", "mode": "fire", "floor": {"value": None}},
        }
    )
    await store.put_cars({"E1": {"id": "E1", "mode": "operator_hold", "floor": {"value": "3"}}})
    await store.put_cars({})
    assert (await store.car("E1"))["mode"] == "operator_hold"
    assert sorted(await store.cars()) == ["E1", "E2"]
    assert (await store.cars())["E2"]["floor"] == {"value": None}


async def test_two_redis_stores_share_the_views() -> None:
    prefix = f"test-{uuid.uuid4().hex[:8]}"
    writer = RedisStore("redis://127.0.0.1:6379/0", prefix=prefix)
    reader = RedisStore("redis://127.0.0.1:6379/0", prefix=prefix)
    try:
        await writer.put_cars({"E1": {"id": "E1", "health": "connected"}})
        assert await reader.car("E1") == {"id": "E1", "health": "connected"}
    finally:
        await writer.clear()
        await writer.aclose()
        await reader.aclose()


test_two_redis_stores_share_the_views = pytest.mark.redis(test_two_redis_stores_share_the_views)
