"""docker-compose.yml's topology, run natively: the same processes with the same settings on
the loopback. The broker's environment and every service's command are read from the compose
file (``docker-compose config``) and only their hosts, ports and paths are changed:
PostgreSQL (a fresh database), Redis, Mosquitto (the machine's), a zenoh router process from
deploy/zenoh/router.json5 (TLS for the robots), the one-shot migration, the broker and the
emulator, and the two broker replicas, started together. Exactly one of them is the arbiter
(GET /api/v1/replica on each); a robot rides over REST through the other (forwarded), then a
robot rides over zenoh through the router, with TLS, following the robot agent's own
procedure, and the arbiter is killed (SIGKILL) while it is in the car: the other replica
takes over and the ride ends on the right floor. The MQTT bridge says "offline" by the dead
arbiter's Last Will, then "online" again from the new arbiter, and holds the final states.
"""

from __future__ import annotations

import asyncio
import json
import re
import signal
import sys
import time
import uuid
from collections.abc import AsyncIterator
from contextlib import AsyncExitStack, asynccontextmanager
from pathlib import Path

import httpx
import pytest
from sqlalchemy.engine import make_url

from robot_agent.link import BrokerLink, Truth
from tests.broker.harness import free_port, make_token, wait_for
from tests.broker.test_mqtt_bridge import asub

from . import robot
from .compose import ROOT, compose_config
from .zenoh_router import Router, client_tls_config, running_router

pytestmark = [pytest.mark.slow, pytest.mark.postgres, pytest.mark.redis, pytest.mark.mqtt]

REPLICAS = ["broker", "broker-2"]  # the compose file's (tests/deploy/test_compose.py)
COMPOSE_HOSTS = ("postgres", "redis", "mosquitto", "zenoh-router", "emulator", *REPLICAS)


def loopback(value: str, changes: dict[str, str]) -> str:
    for old, new in changes.items():
        value = value.replace(old, new)
    left = [h for h in COMPOSE_HOSTS if re.search(rf"(^|[/@]){h}:\d", value)]
    assert not left, f"not on the loopback: {value}"
    return value


class Topology:
    def __init__(self, folder: Path, database_url: str, router: Router) -> None:
        self.folder, self.router = folder, router
        self.services = compose_config("demo")["services"]
        device_port = free_port()
        site = (ROOT / "deploy/demo-site.yaml").read_text()
        assert "host: emulator, port: 7101" in site
        self.site_file = folder / "site.yaml"
        self.site_file.write_text(
            site.replace("host: emulator, port: 7101", f"host: 127.0.0.1, port: {device_port}")
        )
        self.ports = {name: free_port() for name in REPLICAS}
        self.changes = {
            **{f"{name}:8000": f"127.0.0.1:{port}" for name, port in self.ports.items()},
            "/app/deploy/demo-site.yaml": str(self.site_file),
            "/app/": f"{ROOT}/",
            "zenoh-router:7448": router.tcp.removeprefix("tcp/"),
            "redis:6379": "127.0.0.1:6379",
            "mosquitto:1883": "127.0.0.1:1883",
            "0.0.0.0": "127.0.0.1",
        }
        self.prefix = f"test-topology-{uuid.uuid4().hex[:8]}"
        self.database_url = database_url
        self.logs: list[Path] = []

    def env(self, service: str) -> dict[str, str]:
        """The service's compose environment, on the loopback."""
        env = {k: str(v) for k, v in (self.services[service].get("environment") or {}).items()}
        compose_url = make_url(env.pop("BROKER_DATABASE__URL"))
        assert compose_url.drivername == make_url(self.database_url).drivername
        password = self.folder / "postgres_password"  # the compose secret (trust auth here)
        password.write_text("not-checked-on-this-machine\n")
        assert env.pop("BROKER_DATABASE__PASSWORD_FILE") == "/run/secrets/postgres_password"
        local = {k: loopback(v, self.changes) for k, v in env.items()}
        return {
            **local,
            "BROKER_DATABASE__URL": self.database_url,
            "BROKER_DATABASE__PASSWORD_FILE": str(password),
            # this test's own keys in the machine's shared Redis and Mosquitto
            "BROKER_LIVE__REDIS_PREFIX": self.prefix,
            "BROKER_MQTT_BRIDGE__PREFIX": self.prefix,
        }

    def command(self, service: str, **replace: str) -> list[str]:
        command = [str(a) for a in self.services[service]["command"]]
        return [replace.get(a, loopback(a, self.changes)) for a in command]

    @asynccontextmanager
    async def process(
        self, service: str, command: list[str], env: dict[str, str]
    ) -> AsyncIterator[asyncio.subprocess.Process]:
        log = self.folder / f"{service}.log"
        self.logs.append(log)
        with log.open("wb") as out:
            process = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "broker.cli", *command,
                env={"PATH": "/usr/bin:/bin", **env}, stdout=out, stderr=out,
            )  # fmt: skip
        try:
            yield process
        finally:
            if process.returncode is None:
                process.send_signal(signal.SIGTERM)
                try:
                    async with asyncio.timeout(15):
                        await process.wait()
                except TimeoutError:
                    process.kill()
                    await process.wait()

    def show_logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in self.logs if p.exists())


@pytest.mark.parametrize("_databases", ["postgresql"], indirect=True)
async def test_the_compose_topology_runs_rides_natively(tmp_path, empty_database_url) -> None:
    async with AsyncExitStack() as stack:
        router = await stack.enter_async_context(running_router(tmp_path))
        topology = Topology(tmp_path, empty_database_url, router)
        try:
            await run_rides(stack, topology)
        except BaseException:
            print(topology.show_logs())
            raise


async def run_rides(stack: AsyncExitStack, topology: Topology) -> None:
    envs = {name: topology.env(name) for name in REPLICAS}
    migrate_env = topology.env("migrate")
    for env in envs.values():
        assert {k: env[k] for k in migrate_env} == migrate_env  # the same services
    migrate = await stack.enter_async_context(
        topology.process("migrate", topology.command("migrate"), migrate_env)
    )
    assert await migrate.wait() == 0  # the brokers start after it succeeded, as in compose
    emulator_command = topology.command("emulator")
    assert emulator_command[:2] == ["emulate", "--site"]
    emulator_command[emulator_command.index("--people-rate") + 1] = "0"  # a short, sure ride
    await stack.enter_async_context(topology.process("emulator", emulator_command, {}))
    brokers = {}
    for name in REPLICAS:  # both at once, as compose starts them
        command = topology.command(name, **{"8000": str(topology.ports[name])})
        brokers[name] = await stack.enter_async_context(topology.process(name, command, envs[name]))
    http = {
        name: await stack.enter_async_context(
            httpx.AsyncClient(base_url=f"http://127.0.0.1:{port}", timeout=5)
        )
        for name, port in topology.ports.items()
    }
    for client in http.values():
        await wait_for(lambda c=client: _ready(c), within_s=60, every=0.2)
    admin_token = await make_token(topology.database_url)
    for client in http.values():
        client.headers["Authorization"] = f"Bearer {admin_token}"
    # exactly one arbiter, and the other knows it
    status = {name: (await c.get("/api/v1/replica")).json() for name, c in http.items()}
    (arbiter,) = [name for name, s in status.items() if s["role"] == "arbiter"]
    (standby,) = [name for name in REPLICAS if name != arbiter]
    assert status[standby]["role"] == "standby"
    assert status[standby]["arbiter"]["id"] == arbiter == status[arbiter]["id"]
    assert status[standby]["arbiter"]["url"] == envs[arbiter]["BROKER_REPLICA__ADVERTISE_URL"]

    async def connected() -> bool:
        return (await http[standby].get("/api/v1/elevators/E1")).json()["health"] == "connected"

    await wait_for(connected, within_s=30)
    tokens = {}
    for robot_id, name in (("amr-1", arbiter), ("amr-2", standby)):  # REST to each replica
        answer = await http[name].post("/api/v1/robots", json={"id": robot_id})
        assert answer.status_code == 201, answer.text
        tokens[robot_id] = answer.json()["token"]

    # the emulated car's truth is the robots' "eyes" (the services' port: truth is
    # simulation only, not part of the robot API)
    sim = await BrokerLink.open(
        "paper-building", "-", connect=[topology.router.tcp], robot_id="sim"
    )
    stack.push_async_callback(sim.aclose)
    truth: dict[str, Truth] = {}
    feed = sim.truth(["E1"])

    async def watch() -> None:
        async for t in feed:
            truth[t.elevator_id] = t

    watcher = asyncio.create_task(watch())
    stack.callback(watcher.cancel)
    await wait_for(lambda: _has(truth, "E1"), within_s=10)

    # a robot over REST through the standby: forwarded to the arbiter
    rest_robot = await stack.enter_async_context(
        httpx.AsyncClient(
            base_url=http[standby].base_url, timeout=15,
            headers={"Authorization": f"Bearer {tokens['amr-2']}"},
        )
    )  # fmt: skip
    rest_ride, state = await asyncio.wait_for(
        robot.ride(robot.RestLink(rest_robot, "amr-2"), truth, origin="0", destination="2"),
        timeout=180,
    )
    assert state == "completed"
    print(f"{arbiter}: resident memory {_rss_mib(brokers[arbiter].pid):.0f} MiB")  # deploy.md
    print(f"router: resident memory {_rss_mib(topology.router.process.pid):.0f} MiB")

    # a robot over zenoh, over TLS to the router; the arbiter is killed while it rides
    link = await BrokerLink.open(
        "paper-building", tokens["amr-1"], connect=[topology.router.tls], robot_id="amr-1",
        config_file=client_tls_config(topology.folder, topology.router.ca), timeout_s=2.0,
    )  # fmt: skip
    stack.push_async_callback(link.aclose)
    base = f"{topology.prefix}/paper-building"
    statuses = asyncio.create_task(asub(1883, f"{base}/status", count=3, wait_s=120))
    killed: list[float] = []

    async def taken_over() -> bool:
        try:
            return (await http[standby].get("/api/v1/replica")).json()["role"] == "arbiter"
        except httpx.TransportError:
            return False

    async def kill_the_arbiter_in_the_car(state: str) -> None:
        if state == "riding" and not killed:
            brokers[arbiter].send_signal(signal.SIGKILL)
            await brokers[arbiter].wait()
            killed.append(time.monotonic())
            await wait_for(taken_over, within_s=30, every=0.1)
            print(f"kill -9 of {arbiter} in the car: {standby} the arbiter "
                  f"{time.monotonic() - killed[0]:.1f} s later")  # fmt: skip

    zenoh_ride, state = await asyncio.wait_for(
        robot.ride(link, truth, origin="2", destination="0", on_state=kill_the_arbiter_in_the_car),
        timeout=240,
    )
    assert killed and state == "completed"
    now = (await http[standby].get("/api/v1/replica")).json()
    assert now["role"] == "arbiter" and now["epoch"] > status[arbiter]["epoch"]
    rides = {r["robot_id"]: r for r in (await http[standby].get("/api/v1/rides")).json()}
    assert {r: rides[r]["state"] for r in rides} == {"amr-1": "completed", "amr-2": "completed"}
    assert rides["amr-1"]["id"] == zenoh_ride and rides["amr-2"]["id"] == rest_ride

    # MQTT: the dead arbiter's Last Will, then the new arbiter's bridge; the final states
    assert [m[3] for m in await statuses] == ["online", "offline", "online"]
    for ride_id in (rest_ride, zenoh_ride):
        (message,) = await asub(1883, f"{base}/rides/{ride_id}", count=1)
        assert message[0] == "1" and json.loads(message[3])["state"] == "completed"
    (car,) = await asub(1883, f"{base}/elevators/E1", count=1)
    assert json.loads(car[3])["id"] == "E1"
    for topic in ("status", "elevators/E1", "elevators/E2", *(f"rides/{r}" for r in rides)):
        await (await asyncio.create_subprocess_exec(
            "mosquitto_pub", "-r", "-n", "-q", "1", "-t", f"{base}/{topic}"
        )).wait()  # fmt: skip


async def _ready(http: httpx.AsyncClient) -> bool:
    try:
        return (await http.get("/readyz")).status_code == 200
    except httpx.TransportError:
        return False


def _rss_mib(pid: int) -> float:
    status = Path(f"/proc/{pid}/status").read_text()
    return int(status.split("VmRSS:", 1)[1].split()[0]) / 1024


async def _has(mapping: dict[str, Truth], key: str) -> bool:
    return key in mapping
