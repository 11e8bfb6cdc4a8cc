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


@pytest.mark.parametrize("cut", ["arbiter", "standby"])
async def test_a_replica_cut_from_redis_keeps_its_role_and_its_readers_get_every_event(
    pg_url: str, tmp_path: Path, cut: str
) -> None:
    name = "a" if cut == "arbiter" else "b"
    async with TcpProxy(REDIS_PORT) as proxy:
        env = {name: {"BROKER_LIVE__REDIS_URL": f"redis://127.0.0.1:{proxy.port}/0"}}
        async with (
            _scene(pg_url, tmp_path, env=env, zenoh=True) as scene,
            httpx.AsyncClient(
                base_url=scene.b.url, headers={"Authorization": f"Bearer {scene.robot}"},
                timeout=15,
            ) as robot,
        ):  # fmt: skip
            cut_off = scene.a if cut == "arbiter" else scene.b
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
            try:
                ride = await _board(scene, robot)  # through the standby, forwarded
                for events in on.values():
                    await wait_for(lambda e=events: _true("boarding" in _states(e, ride["id"])))
                proxy.cut()
                await wait_for(lambda: _cut_off(cut_off), within_s=30)
                # the rides go on: the arbiter drives the car, the standby forwards
                done = await _ride_on(scene, robot, ride)
                assert (await scene.a.role(), await scene.b.role()) == ("arbiter", "standby")
                # the arbiter's zenoh subscribers got it all, from the arbiter's own bus
                await wait_for(lambda: _true("completed" in on_zenoh))
                # ... while the cut replica's readers could not see the end yet
                assert "completed" not in _states(on[name], ride["id"])
                proxy.heal()
                for events in on.values():
                    await wait_for(
                        lambda e=events: _true("completed" in _states(e, ride["id"])),
                        within_s=30,
                    )
                await wait_for(lambda: _is_ready(cut_off), within_s=30)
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
    # ... every change of the ride, none lost in the cut
    states = [h["to_state"] for h in history]
    assert _squeeze(_states(on["a"], ride["id"])) == _squeeze(states)


async def _is_ready(replica: Process) -> bool:
    return (await _readiness(replica))["code"] == 200
