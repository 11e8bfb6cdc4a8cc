"""The MQTT state bridge (docs/mqtt-bridge.md) against the real Mosquitto, read with the real
``mosquitto_sub``: retained state on connect at QoS 1, a ride followed to its end, its retained
message cleared later, a clean stop and a killed broker both leave "offline", and a restarted
Mosquitto gets the whole state again."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import uuid
from collections.abc import AsyncIterator, Iterator
from contextlib import asynccontextmanager
from pathlib import Path

import pytest

from broker.config import MqttBridgeSettings
from site_model import load_site

from .harness import emulated_site, free_port, make_token, port_open, running_broker, wait_for

pytestmark = pytest.mark.mqtt

ROOT = Path(__file__).resolve().parents[2]
SITE_FILE = ROOT / "examples/paper-building/site.yaml"
SITE = load_site(SITE_FILE)


def sub(port: int, topic: str, *, count: int, wait_s: float = 10.0) -> list[tuple[str, ...]]:
    """`count` messages of `topic` (retained ones first) as (retained, qos, topic, payload);
    fewer if none comes for `wait_s`."""
    done = subprocess.run(
        ["mosquitto_sub", "-h", "127.0.0.1", "-p", str(port), "-q", "1", "-t", topic,
         "-C", str(count), "-W", str(int(wait_s)), "-F", "%r %q %t %p"],
        capture_output=True, text=True, timeout=wait_s + 5,
    )  # fmt: skip
    return [tuple(line.split(" ", 3)) for line in done.stdout.splitlines()]


async def asub(port: int, topic: str, **kwargs) -> list[tuple[str, ...]]:
    return await asyncio.to_thread(sub, port, topic, **kwargs)


@pytest.fixture
def prefix() -> Iterator[str]:
    """A prefix of this test's own; its retained messages are deleted at the end."""
    name = f"test-bridge-{uuid.uuid4().hex[:8]}"
    yield name
    for topic in [f"{name}/{SITE.name}/status"] + [
        f"{name}/{SITE.name}/elevators/{e.id}" for e in SITE.elevators
    ]:
        subprocess.run(["mosquitto_pub", "-p", "1883", "-r", "-n", "-q", "1", "-t", topic])


def payload(message: tuple[str, ...]) -> dict:
    return json.loads(message[3])


async def test_state_is_retained_at_qos_1_and_follows_a_ride(tmp_path, prefix) -> None:
    bridge = MqttBridgeSettings(url="mqtt://127.0.0.1:1883", prefix=prefix, terminal_retain_s=1.0)
    base = f"{prefix}/{SITE.name}"
    database_url = f"sqlite+aiosqlite:///{tmp_path / 'bridge.db'}"
    async with (
        emulated_site(SITE) as (_, site),
        running_broker(database_url, site, mqtt_bridge=bridge) as broker,
    ):
        # once the bridge has published the present (a first reader sees it, retained or
        # live, as it may connect while the bridge starts), a client that connects later
        # gets it retained: status and every car
        assert len(await asub(1883, f"{base}/#", count=3)) == 3
        present = await asub(1883, f"{base}/#", count=3)
        assert {m[2]: (m[0], m[1]) for m in present} == {
            f"{base}/status": ("1", "1"),
            f"{base}/elevators/E1": ("1", "1"),
            f"{base}/elevators/E2": ("1", "1"),
        }
        cars = {m[2]: m for m in present}
        assert cars[f"{base}/status"][3] == "online"
        assert payload(cars[f"{base}/elevators/E1"])["id"] == "E1"

        follower = await asyncio.create_subprocess_exec(
            "mosquitto_sub", "-p", "1883", "-q", "1", "-t", f"{base}/rides/+", "-F", "%t %p",
            stdout=asyncio.subprocess.PIPE,
        )  # fmt: skip
        try:
            await asyncio.sleep(0.5)  # subscribed
            token = await make_token(database_url, robot="amr-1")
            async with broker.client(token) as robot:
                answer = await robot.post(
                    "/api/v1/rides",
                    json={"client_request_id": "r1", "origin": "2", "destination": "0"},
                )
                assert answer.status_code == 201, answer.text
                ride_id = answer.json()["id"]
                cancelled = await robot.post(f"/api/v1/rides/{ride_id}/cancel", json={})
                assert cancelled.status_code == 200, cancelled.text
            states = []
            async with asyncio.timeout(10):
                while "cancelled" not in states:
                    assert follower.stdout is not None
                    topic, body = (await follower.stdout.readline()).decode().split(" ", 1)
                    assert topic == f"{base}/rides/{ride_id}"
                    states.append(json.loads(body)["state"])
            assert states[0] in ("requested", "queued")
        finally:
            follower.kill()
            await follower.wait()
        (retained,) = await asub(1883, f"{base}/rides/{ride_id}", count=1)
        assert retained[0] == "1" and payload(retained)["state"] == "cancelled"

        async def cleared() -> bool:  # terminal_retain_s later, the retained ride is gone
            return not await asub(1883, f"{base}/rides/{ride_id}", count=1, wait_s=1)

        await wait_for(cleared, within_s=10)
    # a clean stop says offline
    (status,) = await asub(1883, f"{base}/status", count=1)
    assert status[3] == "offline"


@asynccontextmanager
async def own_mosquitto(tmp_path: Path, port: int) -> AsyncIterator[asyncio.subprocess.Process]:
    config = tmp_path / "mosquitto.conf"
    config.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\n")
    process = await asyncio.create_subprocess_exec(
        "mosquitto", "-c", str(config), stderr=asyncio.subprocess.DEVNULL
    )
    try:
        await wait_for(lambda: port_open(port), within_s=10)
        yield process
    finally:
        if process.returncode is None:
            process.terminate()
            await process.wait()


async def test_a_restarted_mosquitto_gets_the_whole_state_again(tmp_path) -> None:
    port = free_port()
    bridge = MqttBridgeSettings(url=f"mqtt://127.0.0.1:{port}", prefix="site", keepalive_s=2)
    base = f"site/{SITE.name}"
    database_url = f"sqlite+aiosqlite:///{tmp_path / 'bridge.db'}"

    async def bridge_down(client) -> bool:
        answer = await client.get("/readyz")
        return answer.status_code == 200 and "task:mqtt-bridge" in answer.json()["checks"]

    async def bridge_up(client) -> bool:
        answer = await client.get("/readyz")
        return answer.status_code == 200 and "task:mqtt-bridge" not in answer.json()["checks"]

    async with (
        emulated_site(SITE) as (_, site),
        running_broker(database_url, site, mqtt_bridge=bridge) as broker,
        broker.client() as client,
    ):
        async with own_mosquitto(tmp_path, port):
            assert len(await asub(port, f"{base}/#", count=3)) == 3
        # Mosquitto gone: the bridge's task fails and is restarted with backoff; /readyz shows
        # it, and the broker stays ready (rides do not need the bridge)
        await wait_for(lambda: bridge_down(client), within_s=10)
        async with own_mosquitto(tmp_path, port):  # a fresh one: nothing retained
            present = await asub(port, f"{base}/#", count=3, wait_s=30)
            assert {m[2] for m in present} == {
                f"{base}/status",
                f"{base}/elevators/E1",
                f"{base}/elevators/E2",
            }
            await wait_for(lambda: bridge_up(client), within_s=10)


async def test_a_killed_broker_leaves_offline_by_its_last_will(tmp_path, prefix) -> None:
    base = f"{prefix}/{SITE.name}"
    env = {
        **os.environ,
        "BROKER_DATABASE__URL": f"sqlite+aiosqlite:///{tmp_path / 'will.db'}",
        "BROKER_ZENOH__ENABLED": "false",
        "BROKER_MQTT_BRIDGE__URL": "mqtt://127.0.0.1:1883",
        "BROKER_MQTT_BRIDGE__PREFIX": prefix,
    }
    process = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "broker.cli", "serve", "--site", str(SITE_FILE),
        "--port", str(free_port()),
        env=env, stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL,
    )  # fmt: skip
    try:

        async def online() -> bool:
            status = await asub(1883, f"{base}/status", count=1, wait_s=1)
            return bool(status) and status[0][3] == "online"

        await wait_for(online, within_s=60, every=0.2)
        process.send_signal(signal.SIGKILL)
        await process.wait()
        (status,) = await asub(1883, f"{base}/status", count=1)
        assert status == ("1", "1", f"{base}/status", "offline")
    finally:
        if process.returncode is None:
            process.kill()
            await process.wait()
