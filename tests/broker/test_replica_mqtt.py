"""The MQTT state bridge with two replicas (docs/mqtt-bridge.md, Replicas), against the real
Mosquitto, read with ``mosquitto_sub``: only the arbiter's bridge connects and publishes; the
arbiter partitioned silently (from PostgreSQL cut, from Mosquitto frozen: its connection
stays open, only keepalives could tell) steps down, the other takes over and its bridge takes
over the MQTT session (one client id per site), so the old connection's Last Will goes out at
once, before the new "online", and never later over it; the new arbiter's state is retained.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import uuid
from pathlib import Path

import pytest

from .harness import TcpProxy, wait_for
from .test_mqtt_bridge import asub
from .test_replicas import PG_PORT, SITE, _arbiter_seen_by, _is, _retrying, _scene

pytestmark = [pytest.mark.postgres, pytest.mark.redis, pytest.mark.mqtt, pytest.mark.slow]

MQTT_PORT = 1883
KEEPALIVE_S = 6  # a silent connection's Last Will would come 1.5 x this after it went quiet
RETAIN_S = 10  # an ended ride's retained message is cleared this long after it ended


async def test_only_the_arbiter_publishes_and_a_takeover_leaves_the_new_one_online(
    pg_url: str, tmp_path: Path
) -> None:
    prefix = f"test-replica-bridge-{uuid.uuid4().hex[:8]}"
    base = f"{prefix}/{SITE.name}"
    ride_id = ended_id = None
    async with (
        TcpProxy(PG_PORT) as pg,
        TcpProxy(MQTT_PORT) as mqtt_a,
        TcpProxy(MQTT_PORT) as mqtt_b,
    ):

        def bridge(proxy: TcpProxy) -> dict[str, str]:
            return {
                "BROKER_MQTT_BRIDGE__URL": f"mqtt://127.0.0.1:{proxy.port}",
                "BROKER_MQTT_BRIDGE__PREFIX": prefix,
                "BROKER_MQTT_BRIDGE__KEEPALIVE_S": str(KEEPALIVE_S),
                "BROKER_MQTT_BRIDGE__TERMINAL_RETAIN_S": str(RETAIN_S),
            }

        cut_url = pg_url.replace(f":{PG_PORT}/", f":{pg.port}/")
        env = {"a": bridge(mqtt_a), "b": bridge(mqtt_b)}
        try:
            async with (
                _scene(pg_url, tmp_path, a_database_url=cut_url, env=env) as scene,
                scene.robot_client() as robot,
            ):
                # the arbiter's bridge publishes the present; the standby's never connects
                status = await asub(MQTT_PORT, f"{base}/status", count=1)
                assert [m[3] for m in status] == ["online"]
                (car,) = await asub(MQTT_PORT, f"{base}/elevators/E1", count=1)
                assert car[:2] == ("1", "1") and json.loads(car[3])["id"] == "E1"
                # a ride that ends under a: its message is to be cleared RETAIN_S later
                body = {"client_request_id": "r-0", "origin": "1", "destination": "0"}
                ended_id = (await _retrying(robot, "POST", "/api/v1/rides", json=body)).json()["id"]
                cancel = {"reason": "test"}
                url = f"/api/v1/rides/{ended_id}/cancel"
                assert (await _retrying(robot, "POST", url, json=cancel)).status_code == 200
                assert await _retained(f"{base}/rides/{ended_id}") == "cancelled"
                body = {"client_request_id": "r-1", "origin": "3", "destination": "0"}
                answer = await _retrying(robot, "POST", "/api/v1/rides", json=body)
                assert answer.status_code == 201, answer.text
                ride_id = answer.json()["id"]
                (message,) = await asub(MQTT_PORT, f"{base}/rides/{ride_id}", count=1)
                assert json.loads(message[3])["robot_id"] == "amr-1"
                assert (mqtt_a.connections, mqtt_b.connections) == (1, 0)

                # a partitioned silently: a live subscriber sees everything that follows
                quiet_s = 1.5 * KEEPALIVE_S + 3  # past when a's Last Will would have come
                watching = asyncio.create_task(
                    asub(MQTT_PORT, f"{base}/status", count=10, wait_s=12 + quiet_s)
                )
                await asyncio.sleep(1)  # subscribed: its first message is the retained one
                pg.cut()
                mqtt_a.freeze()
                await wait_for(lambda: _is(scene.a.role(), "standby"), within_s=30)
                await wait_for(lambda: _is(scene.b.role(), "arbiter"), within_s=30)
                await wait_for(lambda: _true(mqtt_b.connections >= 1), within_s=30)
                statuses = [m[3] for m in await watching]
                # online (retained); a's Last Will when b took its session; b's online; and
                # nothing after it, though a's connection went quiet long enough for a Will
                assert statuses == ["online", "offline", "online"], statuses
                (status,) = await asub(MQTT_PORT, f"{base}/status", count=1)
                assert status[:2] == ("1", "1") and status[3] == "online"

                # the new arbiter's state is what is retained
                url = f"/api/v1/rides/{ride_id}/cancel"
                answer = await _retrying(robot, "POST", url, json=cancel)
                assert answer.json()["state"] == "cancelled", answer.text
                assert await _retained(f"{base}/rides/{ride_id}") == "cancelled"
                # both ended rides' messages cleared in their time: the one that ended under
                # a too (b read when from the database)
                for ride in (ended_id, ride_id):
                    await wait_for(lambda r=ride: _gone(f"{base}/rides/{r}"), within_s=30)
                pg.heal()
                mqtt_a.heal()
                await wait_for(lambda: _arbiter_seen_by(scene.a, "b"), within_s=30)
                assert await scene.a.role() == "standby"
                assert mqtt_a.connections == 1  # a standby's bridge stays off
        finally:
            for topic in ["status", "elevators/E1", "elevators/E2"] + (
                [f"rides/{r}" for r in (ride_id, ended_id) if r]
            ):
                clear = ["mosquitto_pub", "-r", "-n", "-q", "1", "-t", f"{base}/{topic}"]
                await asyncio.to_thread(subprocess.run, clear)


async def _true(value):
    return value


async def _retained(topic: str) -> str | None:
    """The state in the ride's retained message; None if there is none."""
    messages = await asub(MQTT_PORT, topic, count=1, wait_s=2)
    if not messages or messages[0][0] != "1" or len(messages[0]) < 4 or not messages[0][3]:
        return None
    return str(json.loads(messages[0][3])["state"])


async def _gone(topic: str) -> bool:
    return await _retained(topic) is None
