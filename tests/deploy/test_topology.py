"""docker-compose.yml's topology, run natively: the same processes with the same settings on
the loopback. The broker's environment and every service's command are read from the compose
file (``docker-compose config``) and only their hosts, ports and paths are changed:
PostgreSQL (a fresh database), Redis, Mosquitto (the machine's), a zenoh router process from
deploy/zenoh/router.json5 (TLS for the robots), the one-shot migration, the broker and the
emulator. A robot rides over zenoh through the router, with TLS, following the robot agent's
own procedure; an operator reads the ride over REST; the MQTT bridge holds the final state;
a killed broker leaves "offline" by its Last Will.

A second broker replica is one more name in `REPLICAS` once the compose file has it.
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

from robot_agent import procedure as proc
from robot_agent.link import BrokerLink, Truth
from tests.broker.harness import free_port, make_token, wait_for
from tests.broker.test_mqtt_bridge import asub

from .compose import ROOT, compose_config
from .zenoh_router import Router, client_tls_config, running_router

pytestmark = [pytest.mark.slow, pytest.mark.postgres, pytest.mark.redis, pytest.mark.mqtt]

REPLICAS = ["broker"]  # with replicas enabled: ["broker", "broker-2"]
COMPOSE_HOSTS = ("postgres", "redis", "mosquitto", "zenoh-router", "emulator")
DRIVE_S = 2.0  # seconds the robot takes to drive in or out
OPEN = 0.3  # door fraction from which the robot's detector says "open"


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
        self.changes = {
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


async def ride_over_zenoh(
    link: BrokerLink, truth: dict[str, Truth], *, origin: str, destination: str
) -> str:
    """One ride as the robot agent does it (robot_agent.procedure), seeing the door through
    the emulated car's truth; the state it ended in."""
    ride, _ = await link.request_ride(
        f"topology-{origin}-{destination}", origin=origin, destination=destination, at_hall=True
    )
    procedure, _ = proc.RideProcedure.start(at_hall=True)
    floor, driving_until, beat = origin, None, time.monotonic()
    while procedure.phase is not proc.Phase.over:
        await asyncio.sleep(0.1)
        if time.monotonic() - beat > 2.0:
            beat = time.monotonic()
            await link.heartbeat()
        ride = await link.ride(ride.id)
        car = truth.get("E1")
        in_car = procedure.phase in (proc.Phase.entering, proc.Phase.inside)
        door_open = car is not None and car.door_fraction > OPEN and (in_car or car.floor == floor)
        arrived = driving_until is not None and time.monotonic() >= driving_until
        if arrived:
            driving_until = None
        view = proc.RideView(proc.Instruction(ride.instruction), ride.state)
        procedure, output = procedure.step(view, proc.Seen(door_open=door_open, arrived=arrived))
        if output.actions and isinstance(output.actions[0], proc.DriveTo):
            driving_until = time.monotonic() + DRIVE_S
        for report in output.reports:
            if isinstance(report, proc.ProgressReport):
                if report.progress is proc.Progress.exited:
                    floor = car.floor if car is not None and car.floor else "between floors"
                ride = await link.progress(ride.id, report.progress)
            else:
                ride = await link.observe(ride.id, report.observation, report.value)
    assert floor == destination
    return (await link.ride(ride.id)).state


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
    env = topology.env("broker")
    assert topology.env("migrate") == env
    migrate = await stack.enter_async_context(
        topology.process("migrate", topology.command("migrate"), env)
    )
    assert await migrate.wait() == 0  # the brokers start after it succeeded, as in compose
    emulator_command = topology.command("emulator")
    assert emulator_command[:2] == ["emulate", "--site"]
    emulator_command[emulator_command.index("--people-rate") + 1] = "0"  # a short, sure ride
    await stack.enter_async_context(topology.process("emulator", emulator_command, {}))
    urls: list[str] = []
    brokers = []
    for name in REPLICAS:
        port = free_port()
        command = topology.command(name, **{"8000": str(port)})
        brokers.append(await stack.enter_async_context(topology.process(name, command, env)))
        urls.append(f"http://127.0.0.1:{port}")
    base = f"{topology.prefix}/paper-building"
    async with httpx.AsyncClient(base_url=urls[0], timeout=5) as http:

        async def ready() -> bool:
            try:
                return (await http.get("/readyz")).status_code == 200
            except httpx.TransportError:
                return False

        await wait_for(ready, within_s=60, every=0.2)
        admin_token = await make_token(topology.database_url)
        http.headers["Authorization"] = f"Bearer {admin_token}"

        async def connected() -> bool:
            return (await http.get("/api/v1/elevators/E1")).json()["health"] == "connected"

        await wait_for(connected, within_s=30)
        answer = await http.post("/api/v1/robots", json={"id": "amr-1"})
        assert answer.status_code == 201, answer.text
        token = answer.json()["token"]

        # the robot: over TLS to the router; the emulated car's truth is its "eyes" (the
        # services' port: truth is simulation only, not part of the robot API)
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
        link = await BrokerLink.open(
            "paper-building", token, connect=[topology.router.tls], robot_id="amr-1",
            config_file=client_tls_config(topology.folder, topology.router.ca),
        )  # fmt: skip
        stack.push_async_callback(link.aclose)
        await wait_for(lambda: _has(truth, "E1"), within_s=10)
        state = await asyncio.wait_for(
            ride_over_zenoh(link, truth, origin="2", destination="0"), timeout=180
        )
        assert state == "completed"
        rides = (await http.get("/api/v1/rides", params={"robot_id": "amr-1"})).json()
        (ride,) = rides
        assert ride["state"] == "completed"

    for name, process in [("broker", brokers[0]), ("router", topology.router.process)]:
        print(f"{name}: resident memory {_rss_mib(process.pid):.0f} MiB")  # docs/deploy.md
    # the MQTT bridge holds the final state, retained
    (mqtt_ride,) = await asub(1883, f"{base}/rides/{ride['id']}", count=1)
    assert mqtt_ride[0] == "1" and json.loads(mqtt_ride[3])["state"] == "completed"
    (car,) = await asub(1883, f"{base}/elevators/E1", count=1)
    assert json.loads(car[3])["id"] == "E1"
    (status,) = await asub(1883, f"{base}/status", count=1)
    assert status[3] == "online"
    # a broker that dies: its Last Will says so
    brokers[0].send_signal(signal.SIGKILL)
    await brokers[0].wait()
    (status,) = await asub(1883, f"{base}/status", count=1)
    assert status[3] == "offline"
    for topic in ("status", "elevators/E1", "elevators/E2", f"rides/{ride['id']}"):
        await (await asyncio.create_subprocess_exec(
            "mosquitto_pub", "-r", "-n", "-q", "1", "-t", f"{base}/{topic}"
        )).wait()  # fmt: skip


def _rss_mib(pid: int) -> float:
    status = Path(f"/proc/{pid}/status").read_text()
    return int(status.split("VmRSS:", 1)[1].split()[0]) / 1024


async def _has(mapping: dict[str, Truth], key: str) -> bool:
    return key in mapping
