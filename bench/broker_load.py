"""Benchmark: a fleet of 1,000 robots and 100 cars against the real broker process.

A generated tower (`--cars` cars, each serving `--floors` floors, with floor and door
feedback; two robots per car) is emulated in a process of its own (`bench.car_process`), each
car's button device on its own loopback TCP port; the broker (`elevator-broker serve`, its own
process, on PostgreSQL by default) drives them. This process runs the robots, as a fleet's
robots would:

- every robot heartbeats every `--heartbeat-s` seconds (jittered) over zenoh, the whole run;
- rides start as a Poisson process (`--ride-rate` per second, random floors, the robot already
  at the hall), each driven to the end over zenoh: the robot follows its ride's publications,
  reports `entered` on `enter` and `exited` on `exit`, and reads its ride when 2 s pass
  without a publication;
- the same number of robots again ask for rides over REST (`POST /api/v1/rides`), at the same
  rate, cancelling each at once (the REST path's round trip, beside zenoh's), to the last
  broker started: with `--replicas 2`, a standby that forwards them to the arbiter.

The robots share `--sessions` zenoh client sessions (a robot's queries carry its own token;
the broker cannot tell them from one session each, and one process cannot hold a thousand).

Measured: the round trip of every zenoh query (`zenoh_p50_ms`, `zenoh_p99_ms`, by kind too),
from the query sent to its reply reaching the robot's zenoh session (stamped on zenoh's thread,
as a robot in its own process would see it, with this process's switch interval at
`--switch-interval-ms` so that the thread waits less for the interpreter's lock;
`zenoh_loop_p99_ms` adds how late the one event loop of this process's thousand robots was
to take the reply), and of every REST request;
the event latency, from the moment an emulated device sends a changed door state (`EVENT` on
its TCP link, stamped in the cars' process) to the moment a robot's session receives the
broker's `elevators/<id>` publication showing it (`event_p99_ms`; both stamps on the machine's
one monotonic clock); queries per second; each process's CPU (share of one core) and memory
(peak RSS) from /proc, and the CPU time the hypervisor stole from the machine meanwhile
(`steal_pct`: on a virtual machine, the figures of a run with much of it are slower for
reasons outside the broker), and how fast the machine ran a fixed Python loop before the load
(`reference_ms`: compare runs at a like reference). The load runs `--duration` seconds
after a warm-up. The last line is key=value pairs.

    python bench/broker_load.py [--robots 1000] [--cars 100] [--duration 60]
        [--database postgresql|sqlite] [--replicas 1] [--router] [--switch-interval-ms 0.5]

Targets (issue 12), on a 2-core machine: zenoh request p99 at most 10 ms and event p99 at most
20 ms at 1,000 robots. For scale: Open-RMF's lift supervisor re-publishes a lift's state once a
second and polls every half second, so its event latency is up to 500-1000 ms.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import gc
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: python bench/broker_load.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import httpx
import redis
import yaml
import zenoh

from bench.api_load import free_port, postgres_database, run_cli
from bench.car_process import CarProcess, event_latencies
from robot_agent.link import BrokerError, BrokerLink, LinkError
from site_model import keys

ROOT = Path(__file__).resolve().parents[1]
REDIS_URL = "redis://127.0.0.1:6379/0"
SITE_NAME = "tower"


def tower(cars: int, floors: int) -> dict[str, Any]:
    """The generated site: `cars` cars side by side on one hall, each serving every floor."""
    waypoints = {}
    for n in range(cars):
        x = 2.0 * n
        waypoints[f"C{n:03d}"] = {"x": x, "y": 0.0, "theta": 1.5707963}
        waypoints[f"C{n:03d}I"] = {"x": x, "y": 2.0, "theta": 1.5707963}
    names = [str(f) for f in range(floors)]
    return {
        "name": SITE_NAME,
        "floors": [
            {"name": name, "elevation": 3.5 * i, "waypoints": waypoints}
            for i, name in enumerate(names)
        ],
        "elevators": [
            {
                "id": f"E{n:03d}",
                "floors": names,
                "capacity": {"robots": 2, "area_m2": 2.0},
                "timing": {"speed_mps": 2.5, "accel_mps2": 1.0},
                "adapter": {"type": "tcp", "host": "127.0.0.1", "port": 1},
                "feedback": True,
                "outside_waypoint": f"C{n:03d}",
                "inside_waypoint": f"C{n:03d}I",
            }
            for n in range(cars)
        ],
    }


def _pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


@dataclass
class Figures:
    zenoh_ms: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    # the same queries, their replies stamped on the robots' zenoh threads (`StampedSession`)
    wire_ms: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    rest_ms: list[float] = field(default_factory=list)
    lag_ms: list[float] = field(default_factory=list)  # this process's event loop, late by
    event_ms: list[float] = field(default_factory=list)
    errors: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    rides_done: int = 0
    rides_started: int = 0

    def zenoh_all(self) -> list[float]:
        return [t for times in self.zenoh_ms.values() for t in times]

    def wire_all(self) -> list[float]:
        return [t for times in self.wire_ms.values() for t in times]


class Timed:
    """A robot's link whose every query is timed into `figures` (by kind)."""

    def __init__(self, link: BrokerLink, figures: Figures, measuring: list[bool]) -> None:
        self.link, self.figures, self.measuring = link, figures, measuring

    async def call(self, kind: str, coro: Any) -> Any:
        start = time.perf_counter()
        try:
            result = await coro
        except BrokerError as exc:
            self.figures.errors[f"{kind}:{exc.code}"] += 1
            raise
        except LinkError as exc:
            self.figures.errors[f"{kind}:{type(exc).__name__}"] += 1
            raise
        if self.measuring[0]:
            self.figures.zenoh_ms[kind].append((time.perf_counter() - start) * 1000)
        return result


class StampedSession:
    """A robots' zenoh session whose query replies are timed on zenoh's own thread as they
    arrive, before they wait for this process's event loop: the round trip a robot running in
    its own process sees. (The thousand robots here share one loop; how late it is comes on
    top in `Timed`'s figures.)"""

    def __init__(self, session: zenoh.Session, figures: Figures, measuring: list[bool]) -> None:
        self._session, self._figures, self._measuring = session, figures, measuring

    def get(self, key: str, handler: Any, **options: Any) -> Any:
        route = keys.parse_api_key(SITE_NAME, key)
        kind = ("read" if route.route == "ride" else route.route) if route else "other"
        start, first = time.perf_counter(), [True]

        def on_reply(reply: zenoh.Reply) -> None:  # on a zenoh thread
            if first[0] and self._measuring[0]:
                self._figures.wire_ms[kind].append((time.perf_counter() - start) * 1000)
            first[0] = False
            handler.callback(reply)

        return self._session.get(key, zenoh.handlers.Callback(on_reply, handler.drop), **options)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._session, name)


class EventClock:
    """The robots' side of the event latency: each publication of a car that shows a door
    state new to the robots' sessions, when it first reached one of them (the change's other
    end is stamped in the cars' process, `bench.car_process`; only receipts while measuring:
    the broker published the cars' first states before the robots subscribed)."""

    def __init__(self, measuring: list[bool]) -> None:
        self.measuring = measuring
        self.doors: dict[str, str] = {}  # car -> the door state last received
        self.received: list[tuple[str, str, float]] = []

    def on_sample(self, loop: asyncio.AbstractEventLoop, sample: zenoh.Sample) -> None:
        at = time.perf_counter()  # on a zenoh thread: stamp first, then hand over
        payload = sample.payload.to_bytes()
        loop.call_soon_threadsafe(self._received, payload, at)

    def _received(self, payload: bytes, at: float) -> None:
        view = json.loads(payload)
        car_id, door = view["id"], view["door"]
        if self.doors.get(car_id) != door:  # the first of the sessions' copies
            self.doors[car_id] = door
            if self.measuring[0]:
                self.received.append((car_id, door, at))


async def robot_rides(
    robot: Timed, floors: list[str], rng: random.Random, stop: asyncio.Event, figures: Figures
) -> None:
    """One ride to its end (or to `stop`): request at the hall, enter, exit."""
    origin, destination = rng.sample(floors, 2)
    link = robot.link
    feed = link.rides()
    try:
        crid = f"r-{rng.getrandbits(48):012x}"
        ride, _ = await robot.call(
            "request", link.request_ride(crid, origin, destination, at_hall=True)
        )
        figures.rides_started += 1
        state = ride
        while not stop.is_set():
            if state.instruction == "enter" and state.state == "boarding":
                state = await robot.call("progress", link.progress(ride.id, "entered"))
                continue
            if state.instruction == "exit" and state.state == "alighting":
                state = await robot.call("progress", link.progress(ride.id, "exited"))
                continue
            if state.state in ("completed", "failed", "cancelled", "expired"):
                figures.rides_done += state.state == "completed"
                return
            updated = False
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(2.0):
                    async for update in feed:
                        if update.id == ride.id:
                            state, updated = update, True
                            break
            if not updated:  # nothing published for 2 s: read it
                state = await robot.call("read", link.ride(ride.id))
        with contextlib.suppress(LinkError):
            await link.cancel(ride.id, "benchmark over")
    except LinkError:
        pass
    finally:
        feed.close()


async def loop_lag(figures: Figures, measuring: list[bool], stop: asyncio.Event) -> None:
    """How late this process's own event loop runs a 1 ms timer: the part of every latency
    measured here that is the robots' side, not the broker's."""
    while not stop.is_set():
        start = time.perf_counter()
        await asyncio.sleep(0.001)
        if measuring[0]:
            figures.lag_ms.append((time.perf_counter() - start) * 1000 - 1.0)


async def heartbeats(robot: Timed, period_s: float, stop: asyncio.Event) -> None:
    await asyncio.sleep(random.Random(robot.link.robot_id).uniform(0, period_s))
    while not stop.is_set():
        with contextlib.suppress(LinkError):
            await robot.call("heartbeat", robot.link.heartbeat())
        await asyncio.sleep(period_s)


def machine_ticks() -> tuple[int, int]:
    """The machine's CPU time since boot, in ticks: (all of it, stolen by the hypervisor) from
    /proc/stat. On a virtual machine the steal is time the host gave another guest: latency
    figures of a run with much of it are slower for reasons outside the broker."""
    fields = [int(f) for f in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9]]
    return sum(fields), fields[7]


def reference_ms() -> float:
    """How fast this machine runs Python now: the best of five runs of a fixed loop, before
    any load. On a shared host it varies within a day, and the broker's figures with it (its
    CPU for the same load, 0.27 to 0.45 of a core on 2026-12-23): compare runs at a like
    reference."""
    best = float("inf")
    for _ in range(5):
        start = time.perf_counter()
        sum(i * i for i in range(300_000))
        best = min(best, time.perf_counter() - start)
    return best * 1000


class ProcStat:
    """A process's CPU time and peak resident memory, from /proc."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.ticks = os.sysconf("SC_CLK_TCK")

    def cpu_s(self) -> float:
        fields = Path(f"/proc/{self.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / self.ticks

    def peak_rss_mb(self) -> float:
        for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
        return float("nan")


@contextlib.asynccontextmanager
async def brokers(
    site_file: Path, database_url: str, replicas: int, folder: Path, *, router: bool
) -> AsyncIterator[tuple[list[subprocess.Popen[bytes]], list[str], str, str]]:
    """`replicas` broker processes; yields them (and the router, last), their
    REST URLs, the robots' zenoh endpoint and an admin token. Several replicas run as
    docs/deploy.md says: PostgreSQL, Redis, one arbiter. They start one after the other, each
    once the one before is ready, so the first is the arbiter (only it answers queries).
    The robots' endpoint is the first broker's (the others connect to it), or with `router`
    a zenoh router's (`elevator-broker zenoh-router`, deploy/zenoh/router.json5 on plain TCP)
    that every broker connects to as a client, as in docker-compose.yml: a query goes through
    the router to the arbiter and back."""
    env = {**os.environ, "BROKER_LEASES__TTL_S": "30", "BROKER_EMULATOR__PEOPLE_RATE": "0"}
    run_cli("migrate", "--database-url", database_url, env=env)
    admin = run_cli(
        "token", "create", "--operator", "bench", "--role", "admin",
        "--database-url", database_url, env=env,
    )  # fmt: skip
    prefix = f"bench-{os.getpid()}-{time.time_ns()}"
    if replicas > 1:  # one arbiter by a lease in PostgreSQL, events through Redis
        env |= {"BROKER_LIVE__REDIS_URL": REDIS_URL, "BROKER_LIVE__REDIS_PREFIX": prefix}
    logs = contextlib.ExitStack()
    processes: list[subprocess.Popen[bytes]] = []
    urls: list[str] = []
    endpoints: list[str] = []
    routers: list[subprocess.Popen[bytes]] = []
    try:
        if router:
            endpoints.append(f"tcp/127.0.0.1:{free_port()}")
            routers.append(subprocess.Popen(  # noqa: ASYNC220  (started once, before any load)
                [sys.executable, "-m", "broker.cli", "zenoh-router", "--config",
                 str(ROOT / "deploy/zenoh/router.json5"),
                 "--set", f"listen/endpoints={json.dumps(endpoints)}"],
                stdout=subprocess.DEVNULL,
                stderr=logs.enter_context((folder / "router.log").open("w")),
            ))  # fmt: skip
            env |= {"BROKER_ZENOH__MODE": "client", "BROKER_ZENOH__CONNECT": json.dumps(endpoints)}
        async with httpx.AsyncClient(timeout=5.0) as client:
            for n in range(replicas):
                port, endpoint = free_port(), f"tcp/127.0.0.1:{free_port()}"
                url = f"http://127.0.0.1:{port}"
                replica_env = dict(env)
                if not router:
                    replica_env["BROKER_ZENOH__LISTEN"] = json.dumps([endpoint])
                    if endpoints:
                        replica_env["BROKER_ZENOH__CONNECT"] = json.dumps(endpoints[:1])
                    endpoints.append(endpoint)
                if replicas > 1:
                    replica_env |= {"BROKER_REPLICA__ENABLED": "true",
                                    "BROKER_REPLICA__ID": f"r{n}",
                                    "BROKER_REPLICA__ADVERTISE_URL": url}  # fmt: skip
                processes.append(subprocess.Popen(  # noqa: ASYNC220  (before any load)
                    [sys.executable, "-m", "broker.cli", "serve", "--site", str(site_file),
                     "--database-url", database_url, "--port", str(port)],
                    env=replica_env, stdout=subprocess.DEVNULL,
                    stderr=logs.enter_context((folder / f"broker-{n}.log").open("w")),
                ))  # fmt: skip
                urls.append(url)
                for _ in range(600):
                    with contextlib.suppress(httpx.HTTPError):
                        if (await client.get(f"{url}/readyz")).status_code == 200:
                            break
                    await asyncio.sleep(0.1)
                else:
                    raise RuntimeError(f"the broker at {url} did not become ready (see {folder})")
        yield [*processes, *routers], urls, endpoints[0], admin
    finally:
        started = [*processes, *routers]
        for process in started:
            process.terminate()
        for process in started:
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
        logs.close()
        if replicas > 1:  # the live views and the event stream of this run
            with redis.Redis.from_url(REDIS_URL) as client:
                keys = list(client.scan_iter(f"{prefix}:*"))
                if keys:
                    client.delete(*keys)


async def register(url: str, admin: str, robots: int) -> list[tuple[str, str]]:
    """`robots` robots registered over REST: (id, token) each."""
    gate = asyncio.Semaphore(8)

    async def one(client: httpx.AsyncClient, i: int) -> tuple[str, str]:
        robot_id = f"amr-{i:04d}"
        async with gate:
            for _ in range(50):
                answer = await client.post("/api/v1/robots", json={"id": robot_id})
                if answer.status_code == 201:
                    return robot_id, str(answer.json()["token"])
                await asyncio.sleep(0.2)  # 503 while the database is busy: try again
        raise RuntimeError(f"registering {robot_id}: {answer.status_code} {answer.text}")

    headers = {"Authorization": f"Bearer {admin}"}
    async with httpx.AsyncClient(base_url=url, headers=headers, timeout=10.0) as client:
        return list(await asyncio.gather(*(one(client, i) for i in range(robots))))


async def rest_rides(
    url: str, fleet: list[tuple[str, str]], rate: float, stop: asyncio.Event,
    figures: Figures, measuring: list[bool], rng: random.Random, floors: list[str],
) -> None:  # fmt: skip
    """Rides asked over REST at `rate` per second, each cancelled at once."""
    tasks: set[asyncio.Task[None]] = set()
    async with httpx.AsyncClient(base_url=url, timeout=10.0) as client:

        async def one(robot_id: str, token: str) -> None:
            origin, destination = rng.sample(floors, 2)
            headers = {"Authorization": f"Bearer {token}"}
            body = {"client_request_id": f"rest-{rng.getrandbits(48):012x}",
                    "origin": origin, "destination": destination}  # fmt: skip
            start = time.perf_counter()
            answer = await client.post("/api/v1/rides", json=body, headers=headers)
            if measuring[0]:
                figures.rest_ms.append((time.perf_counter() - start) * 1000)
            if answer.status_code != 201:
                figures.errors[f"rest:{answer.status_code}"] += 1
                return
            ride_id = answer.json()["id"]
            await client.post(f"/api/v1/rides/{ride_id}/cancel", json={}, headers=headers)

        free = list(fleet)
        while not stop.is_set():
            await asyncio.sleep(rng.expovariate(rate))
            if not free:
                continue
            robot = free.pop(rng.randrange(len(free)))
            task = asyncio.create_task(one(*robot))
            tasks.add(task)
            task.add_done_callback(lambda t, robot=robot: (tasks.discard(t), free.append(robot)))
        await asyncio.gather(*tasks, return_exceptions=True)


async def main(options: argparse.Namespace) -> dict[str, Any]:
    # A reply is stamped on the zenoh thread that takes it, once that thread holds the
    # interpreter's lock, which the thousand robots' loop holds about half the time: with
    # Python's 5 ms switch interval that wait is in the figures, which a robot in its own
    # process would not see (p99 1 to 1.5 ms more, measured). The broker keeps the default.
    previous = sys.getswitchinterval()
    sys.setswitchinterval(options.switch_interval_ms / 1000)
    try:
        return await measure(options)
    finally:
        sys.setswitchinterval(previous)


async def measure(options: argparse.Namespace) -> dict[str, Any]:
    rng = random.Random(options.seed)
    folder = Path(tempfile.mkdtemp(prefix="bench-broker-load-"))
    template = folder / "template.yaml"
    template.write_text(yaml.safe_dump(tower(options.cars, options.floors)))
    figures, measuring = Figures(), [False]
    clock = EventClock(measuring)
    with (folder / "cars.log").open("w") as cars_log:
        cars = CarProcess(template, options.seed, cars_log)
        async with cars:
            usage = await run_fleet(options, folder, cars, figures, measuring, clock, rng)
            sent = await cars.stop()
    figures.event_ms = event_latencies(sent, clock.received)
    return report(options, figures, usage)


async def run_fleet(
    options: argparse.Namespace, folder: Path, cars: CarProcess, figures: Figures,
    measuring: list[bool], clock: EventClock, rng: random.Random,
) -> Usage:  # fmt: skip
    """The brokers on the cars' site and the fleet's load on them, measured."""
    reference = reference_ms()  # before any load of this run
    site_file = folder / "site.yaml"
    bound = tower(options.cars, options.floors)
    for spec in bound["elevators"]:
        spec["adapter"]["port"] = cars.ports[spec["id"]]
    site_file.write_text(yaml.safe_dump(bound))
    database: contextlib.AbstractAsyncContextManager[str] = (
        postgres_database(options.postgres_admin)
        if options.database == "postgresql"
        else contextlib.nullcontext(f"sqlite+aiosqlite:///{folder}/broker.db")
    )
    async with database as database_url, brokers(
        site_file, database_url, options.replicas, folder, router=options.router
    ) as (
        processes, urls, endpoint, admin,
    ):  # fmt: skip
        fleet = await register(urls[0], admin, options.robots)
        zenoh_fleet, rest_fleet = fleet[: options.robots // 2], fleet[options.robots // 2 :]
        config = zenoh.Config.from_json5(json.dumps({
            "mode": "client", "connect": {"endpoints": [endpoint]},
            "scouting": {"multicast": {"enabled": False}},
        }))  # fmt: skip
        sessions = [await asyncio.to_thread(zenoh.open, config) for _ in range(options.sessions)]
        stamped = [StampedSession(s, figures, measuring) for s in sessions]
        loop = asyncio.get_running_loop()
        subscribers = [
            s.declare_subscriber(
                keys.elevator_key(SITE_NAME, "*"), lambda x: clock.on_sample(loop, x)
            )
            for s in sessions
        ]
        robots = [
            Timed(BrokerLink(stamped[i % len(stamped)], SITE_NAME, token, robot_id, 10.0),
                  figures, measuring)
            for i, (robot_id, token) in enumerate(fleet)
        ]  # fmt: skip
        stop = asyncio.Event()
        floors = [str(f) for f in range(options.floors)]
        background = [asyncio.create_task(heartbeats(r, options.heartbeat_s, stop)) for r in robots]
        riders = robots[: len(zenoh_fleet)]
        rides: set[asyncio.Task[None]] = set()

        async def start_rides() -> None:
            idle = list(riders)
            while not stop.is_set():
                await asyncio.sleep(rng.expovariate(options.ride_rate))
                if not idle or stop.is_set():  # none after the load (the brokers stop)
                    continue
                robot = idle.pop(rng.randrange(len(idle)))
                task = asyncio.create_task(robot_rides(robot, floors, rng, stop, figures))
                rides.add(task)
                task.add_done_callback(
                    lambda t, robot=robot: (rides.discard(t), idle.append(robot))
                )

        background.append(asyncio.create_task(start_rides()))
        background.append(asyncio.create_task(loop_lag(figures, measuring, stop)))
        gc.collect()
        gc.freeze()  # as `serve` does: the set-up out of the collector's full scans
        background.append(asyncio.create_task(rest_rides(
            urls[-1], rest_fleet, options.ride_rate, stop, figures, measuring, rng, floors,
        )))  # fmt: skip
        stats = [ProcStat(p.pid) for p in processes] + [ProcStat(cars.pid), ProcStat(os.getpid())]
        await asyncio.sleep(options.warmup)
        await cars.measure(True)
        measuring[0] = True
        cpu0, start, ticks0 = [s.cpu_s() for s in stats], time.perf_counter(), machine_ticks()
        await asyncio.sleep(options.duration)
        measuring[0] = False
        await cars.measure(False)
        wall = time.perf_counter() - start
        cpu = [(s.cpu_s() - c) / wall for s, c in zip(stats, cpu0, strict=True)]
        rss = [s.peak_rss_mb() for s in stats]
        (total, stolen), (total0, stolen0) = machine_ticks(), ticks0
        steal = (stolen - stolen0) / max(1, total - total0)
        stop.set()
        await asyncio.gather(*background, *rides, return_exceptions=True)
        for subscriber in subscribers:
            subscriber.undeclare()
        for session in sessions:
            session.close()
    return Usage(wall, cpu[:-2], rss[:-2], cpu[-2], rss[-2], cpu[-1], steal, reference)


@dataclass(frozen=True)
class Usage:
    """Seconds measured; the brokers' (and the router's) CPU, a share of one core, and peak
    RSS in MB; the emulated cars' process's; this process's CPU; the machine's CPU steal."""

    wall: float
    cpu: list[float]
    rss: list[float]
    cars_cpu: float
    cars_rss: float
    own_cpu: float
    steal: float  # the share of the machine's CPU time the hypervisor took (`machine_ticks`)
    reference_ms: float  # `reference_ms`, before the load


def report(options: argparse.Namespace, figures: Figures, usage: Usage) -> dict[str, Any]:
    wall, cpu, rss = usage.wall, usage.cpu, usage.rss
    print(
        f"\n### {options.robots} robots ({options.robots // 2} over zenoh on "
        f"{options.sessions} sessions, {options.robots - options.robots // 2} over REST), "
        f"{options.cars} cars x {options.floors} floors, {options.replicas} broker "
        f"replica(s) on {options.database}, zenoh "
        f"{'through a router' if options.router else 'to the arbiter directly'}; "
        f"{wall:.0f} s measured\n"
    )
    print("| traffic | count | per s | p50 ms | p99 ms | max ms |")
    print("|---|---|---|---|---|---|")
    rows = {f"zenoh {k}": v for k, v in sorted(figures.wire_ms.items())}
    rows |= {
        "zenoh, all queries": figures.wire_all(),
        "zenoh, all queries, as this process's loop sees them": figures.zenoh_all(),
        "REST POST /rides": figures.rest_ms,
        "event: device -> robot": figures.event_ms,
    }
    for name, times in rows.items():
        print(
            f"| {name} | {len(times)} | {len(times) / wall:.0f} | {_pct(times, 0.5):.1f} | "
            f"{_pct(times, 0.99):.1f} | {max(times, default=float('nan')):.1f} |"
        )
    errors = ", ".join(f"{k} {v}" for k, v in sorted(figures.errors.items())) or "none"
    print(f"\n- errors: {errors}")
    print(f"- rides over zenoh: {figures.rides_started} started, {figures.rides_done} completed")
    for n, (c, r) in enumerate(zip(cpu, rss, strict=True)):
        if n == options.replicas:
            name = "zenoh router (the robots' and the brokers' zenoh endpoint)"
        else:
            name = f"broker {n}" + (" (the arbiter)" if n == 0 and options.replicas > 1 else "")
        print(f"- {name}: CPU {100 * c:.0f} % of one core, peak RSS {r:.0f} MB")
    print(
        f"- the emulated cars (their own process, `bench.car_process`): CPU "
        f"{100 * usage.cars_cpu:.0f} % of one core, peak RSS {usage.cars_rss:.0f} MB"
    )
    print(
        f"- this process (the robots): CPU {100 * usage.own_cpu:.0f} % of one core; "
        f"its event loop late by p50 {_pct(figures.lag_ms, 0.5):.1f} ms, p99 "
        f"{_pct(figures.lag_ms, 0.99):.1f} ms (in the REST figures and the 'as this "
        "process's loop sees them' row; the zenoh rows are stamped on zenoh's threads)"
    )
    print(
        f"- the machine: {os.cpu_count()} cores, {100 * usage.steal:.1f} % of their time stolen "
        f"by the hypervisor while measuring; its Python reference loop {usage.reference_ms:.1f} "
        "ms before the load (compare runs at a like reference)"
    )
    print("- Open-RMF's lift supervisor: state re-published once a second, polled every 0.5 s")
    queries, looped = figures.wire_all(), figures.zenoh_all()
    summary = {
        "robots": options.robots,
        "cars": options.cars,
        "replicas": options.replicas,
        "database": options.database,
        "zenoh_via": "router" if options.router else "broker",
        "zenoh_p50_ms": round(_pct(queries, 0.5), 2),
        "zenoh_p99_ms": round(_pct(queries, 0.99), 2),
        "zenoh_request_p99_ms": round(_pct(figures.wire_ms["request"], 0.99), 2),
        "zenoh_loop_p99_ms": round(_pct(looped, 0.99), 2),
        "rest_p99_ms": round(_pct(figures.rest_ms, 0.99), 2),
        "event_p50_ms": round(_pct(figures.event_ms, 0.5), 2),
        "event_p99_ms": round(_pct(figures.event_ms, 0.99), 2),
        "requests_per_s": round((len(looped) + len(figures.rest_ms)) / wall),
        "errors": sum(figures.errors.values()),
        "rides_completed": figures.rides_done,
        "client_lag_p99_ms": round(_pct(figures.lag_ms, 0.99), 2),
        "broker_cpu": round(sum(cpu[: options.replicas]), 2),
        "broker_rss_mb": round(max(rss[: options.replicas])),
        "steal_pct": round(100 * usage.steal, 1),
        "reference_ms": round(usage.reference_ms, 1),
    }
    print(" ".join(f"{k}={v}" for k, v in summary.items()))
    return summary


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", type=int, default=1000)
    parser.add_argument("--cars", type=int, default=100)
    parser.add_argument("--floors", type=int, default=10)
    parser.add_argument("--sessions", type=int, default=20, help="zenoh sessions the robots share")
    parser.add_argument("--heartbeat-s", type=float, default=2.5)
    parser.add_argument("--ride-rate", type=float, default=2.0, help="rides started per second")
    parser.add_argument("--warmup", type=float, default=10.0)
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--database", choices=("postgresql", "sqlite"), default="postgresql")
    parser.add_argument("--postgres-admin", default="postgresql://postgres@127.0.0.1:5432/postgres")
    parser.add_argument("--replicas", type=int, default=1)
    parser.add_argument(
        "--router", action="store_true",
        help="robots and brokers meet at a zenoh router process (docker-compose.yml's topology)",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--switch-interval-ms", type=float, default=0.5,
        help="this process's sys.setswitchinterval (Python's default is 5 ms)",
    )  # fmt: skip
    return parser.parse_args(argv)


if __name__ == "__main__":
    asyncio.run(main(parse()))
