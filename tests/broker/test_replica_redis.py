"""A replica cut from Redis (not PostgreSQL), with real `serve` processes (docs/design.md,
Replicas, "Cut from Redis").

Redis carries the events between replicas; it does not decide who drives the cars (the
PostgreSQL lease does). So a replica cut from Redis keeps its role: the arbiter goes on
driving the cars and answering (REST, and zenoh, whose subscribers it feeds from its own
bus), the standby goes on forwarding; the cut replica reports `not ready` (`event_stream`),
and when Redis is back its readers get every event they missed, in order, with the same ids
as the other replica's readers: nothing lost, nothing repeated, no gap.
"""

from __future__ import annotations

import asyncio
import contextlib
from pathlib import Path

import httpx
import pytest

from robot_agent.link import BrokerLink

from .harness import TcpProxy, wait_for
from .test_replicas import (
    SITE,
    Process,
    _board,
    _get,
    _read_events,
    _ride_on,
    _scene,
    _squeeze,
    _states,
    _true,
)

pytestmark = [pytest.mark.postgres, pytest.mark.redis, pytest.mark.slow]

REDIS_PORT = 6379


async def _readiness(replica: Process) -> dict:
    async with httpx.AsyncClient(timeout=10) as client:
        answer = await client.get(f"{replica.url}/readyz")
    return {**answer.json(), "code": answer.status_code}


async def _cut_off(replica: Process) -> bool:
    ready = await _readiness(replica)
    return ready["code"] == 503 and ready["checks"]["event_stream"].startswith("error")


async def test_a_replica_cut_from_redis_keeps_its_role_and_its_readers_get_every_event(
    pg_url: str, tmp_path: Path
) -> None:
    """The standby cut while the robot asks and boards; then the arbiter while it rides."""
    async with TcpProxy(REDIS_PORT) as to_a, TcpProxy(REDIS_PORT) as to_b:
        env = {
            name: {"BROKER_LIVE__REDIS_URL": f"redis://127.0.0.1:{proxy.port}/0"}
            for name, proxy in (("a", to_a), ("b", to_b))
        }
        async with (
            _scene(pg_url, tmp_path, env=env, zenoh=True) as scene,
            scene.robot_client() as robot,
        ):
            link = await BrokerLink.open(
                SITE.name, scene.robot, connect=[scene.a.zenoh], robot_id="amr-1"
            )
            on_zenoh: list[str] = []
            feed = link.rides()

            async def watch() -> None:
                async for ride in feed:
                    on_zenoh.append(ride.state)

            on = {"a": [], "b": []}
            tasks = [asyncio.create_task(watch())] + [
                asyncio.create_task(_read_events(r.url, scene.admin, on[r.name]))
                for r in (scene.a, scene.b)
            ]

            async def seen(events: list[dict], state: str) -> bool:
                return state in _states(events, ride["id"])

            try:
                # the standby cut: it forwards the robot's requests all the same
                to_b.cut()
                await wait_for(lambda: _cut_off(scene.b), within_s=30)
                ride = await _board(scene, robot)  # through the standby, forwarded
                await wait_for(lambda: seen(on["a"], "boarding"))
                assert not await seen(on["b"], "boarding")  # its readers wait for Redis
                assert (await scene.a.role(), await scene.b.role()) == ("arbiter", "standby")
                to_b.heal()
                await wait_for(lambda: seen(on["b"], "boarding"), within_s=30)
                await wait_for(lambda: _is_ready(scene.b), within_s=30)
                # the arbiter cut: it drives the car to the end all the same
                to_a.cut()
                await wait_for(lambda: _cut_off(scene.a), within_s=30)
                done = await _ride_on(scene, robot, ride)
                assert (await scene.a.role(), await scene.b.role()) == ("arbiter", "standby")
                # the arbiter's zenoh subscribers got it all, from the arbiter's own bus ...
                await wait_for(lambda: _true("completed" in on_zenoh))
                # ... while no replica's readers could see the end yet (not in the stream)
                assert not await seen(on["a"], "completed")
                assert not await seen(on["b"], "completed")
                to_a.heal()
                for events in on.values():
                    await wait_for(lambda e=events: seen(e, "completed"), within_s=30)
                await wait_for(lambda: _is_ready(scene.a), within_s=30)
                history = (await _get(scene.b.url, scene.admin, f"/api/v1/rides/{ride['id']}"))[
                    "history"
                ]
            finally:
                feed.close()
                for task in tasks:  # an open stream would keep a replica from stopping
                    task.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await task
                await link.aclose()
    assert done["state"] == "completed"
    # both replicas' readers: the same events, the same ids, in order ...
    assert on["a"] == on["b"]
    ids = [e["id"] for e in on["a"]]
    assert ids == sorted(set(ids))
    # ... every change of the ride, none lost in the cuts
    states = [h["to_state"] for h in history]
    assert _squeeze(_states(on["a"], ride["id"])) == _squeeze(states)


async def _is_ready(replica: Process) -> bool:
    return (await _readiness(replica))["code"] == 200
