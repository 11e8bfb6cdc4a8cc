"""Benchmark: a fleet asking at once, against the real `elevator-broker serve` process.

Runs the broker (with the example building's cars emulated in its process) on SQLite and on
PostgreSQL, one after the other, and loads it over HTTP from this process, as robots written
from docs/api.md would:

- `burst50`: 50 robots post a ride at the same moment;
- `rides1000`: 1,000 robots each ask for a ride, 50 requests in flight;
- `reads1000`: 1,000 reads (`GET /elevators`, `GET /rides/{id}`), 50 in flight;
- `resend20`: one robot sends the same request 20 times at once (one 201, nineteen 200, one
  ride);
- `assign@W`: the time of a ride request that needs a car (`at_hall`) while W rides already
  wait at the hall (W = 10, 100, 1000): the cost of assignment as the queue grows.

    python bench/api_load.py [--backends sqlite,postgresql] [--postgres-admin URL]

Targets (issue 8): 0 x 5xx everywhere; burst50 50 created; rides1000 and reads1000 p99 at most
50 ms; resend20 one 201. Prints a table per scenario with the back-ends side by side and, last,
a line of key=value pairs.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from collections import Counter
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SITE = ROOT / "examples/paper-building/site.yaml"
IN_FLIGHT = 50


@dataclass
class Answer:
    status_code: int
    body: bytes

    def json(self) -> Any:
        return json.loads(self.body)


class Wire:
    """A lean HTTP/1.1 client over keep-alive connections, so that the figures are the
    broker's and not the client's (httpx costs about a millisecond of CPU a request)."""

    def __init__(self, url: str, connections: int) -> None:
        host, port = url.removeprefix("http://").split(":")
        self._address = (host, int(port))
        self._idle: asyncio.Queue[tuple[asyncio.StreamReader, asyncio.StreamWriter]] = (
            asyncio.Queue()
        )
        self._connections = connections
        self._opened = 0

    async def request(
        self, method: str, path: str, *, token: str, body: object | None = None
    ) -> Answer:
        payload = b"" if body is None else json.dumps(body).encode()
        head = (
            f"{method} {path} HTTP/1.1\r\nHost: broker\r\nAuthorization: Bearer {token}\r\n"
            f"Content-Type: application/json\r\nContent-Length: {len(payload)}\r\n\r\n"
        )
        if self._idle.empty() and self._opened < self._connections:
            self._opened += 1
            reader, writer = await asyncio.open_connection(*self._address)
        else:
            reader, writer = await self._idle.get()
        writer.write(head.encode() + payload)
        status_line = await reader.readline()
        length = 0
        while (line := await reader.readline()) not in (b"\r\n", b""):
            name, _, value = line.decode("latin-1").partition(":")
            if name.lower() == "content-length":
                length = int(value)
        answer = Answer(int(status_line.split()[1]), await reader.readexactly(length))
        self._idle.put_nowait((reader, writer))
        return answer

    async def aclose(self) -> None:
        while not self._idle.empty():
            _, writer = self._idle.get_nowait()
            writer.close()


@dataclass
class Run:
    latencies_ms: list[float] = field(default_factory=list)
    statuses: Counter[int] = field(default_factory=Counter)
    seconds: float = 0.0
    extra: dict[str, object] = field(default_factory=dict)

    @property
    def errors_5xx(self) -> int:
        return sum(n for s, n in self.statuses.items() if s >= 500)

    def pct(self, q: float) -> float:
        if not self.latencies_ms:
            return 0.0
        ordered = sorted(self.latencies_ms)
        return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run_cli(*args: str, env: dict[str, str]) -> str:
    done = subprocess.run(
        [sys.executable, "-m", "broker.cli", *args], env=env, capture_output=True, text=True,
        check=True,
    )  # fmt: skip
    return done.stdout.strip()


@contextlib.asynccontextmanager
async def served(database_url: str, log: Path) -> AsyncIterator[tuple[str, str]]:
    """The broker serving the example building (its log in `log`); yields its URL and an
    admin token."""
    port = free_port()
    env = {
        **os.environ,
        "BROKER_LEASES__TTL_S": "300",
        "BROKER_EMULATOR__PEOPLE_RATE": "0",
        "BROKER_ZENOH__ENABLED": "false",
    }  # REST only: never on zenoh's default port
    run_cli("migrate", "--database-url", database_url, env=env)
    token = run_cli(
        "token", "create", "--operator", "bench", "--role", "admin",
        "--database-url", database_url, env=env,
    )  # fmt: skip
    process = subprocess.Popen(  # noqa: ASYNC220  (started once, before any load)
        [sys.executable, "-m", "broker.cli", "serve", "--site", str(SITE), "--emulate",
         "--database-url", database_url, "--port", str(port)],
        env=env, stdout=subprocess.DEVNULL, stderr=log.open("w"),
    )  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(200):
            probe = Wire(url, connections=1)
            with contextlib.suppress(OSError, asyncio.IncompleteReadError):
                if (await probe.request("GET", "/readyz", token="-")).status_code == 200:
                    await probe.aclose()
                    break
            await probe.aclose()
            await asyncio.sleep(0.1)
        else:
            raise RuntimeError("the broker did not become ready")
        yield url, token
    finally:
        process.terminate()
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            tail = "\n".join(log.read_text().splitlines()[-30:])  # noqa: ASYNC240
            raise RuntimeError(
                f"the broker did not stop within 30 s; its log ends:\n{tail}"
            ) from None


async def _timed(run: Run, call: Callable[[], Awaitable[Answer]]) -> Answer | None:
    start = time.perf_counter()
    try:
        answer = await call()
    except (OSError, asyncio.IncompleteReadError, ValueError):
        run.statuses[0] += 1
        return None
    run.latencies_ms.append((time.perf_counter() - start) * 1000)
    run.statuses[answer.status_code] += 1
    return answer


async def _many(
    run: Run, calls: list[Callable[[], Awaitable[Answer]]], in_flight: int
) -> list[Answer | None]:
    gate = asyncio.Semaphore(in_flight)

    async def one(call: Callable[[], Awaitable[Answer]]) -> Answer | None:
        async with gate:
            return await _timed(run, call)

    start = time.perf_counter()
    answers = await asyncio.gather(*(one(c) for c in calls))
    run.seconds = time.perf_counter() - start
    return list(answers)


async def _register(client: Wire, admin: str, n: int, tag: str) -> list[str]:
    gate = asyncio.Semaphore(20)

    async def one(i: int) -> str:
        async with gate:
            answer = await client.request(
                "POST", "/api/v1/robots", token=admin,
                body={"id": f"{tag}-{i}", "footprint_m2": 0.3},
            )  # fmt: skip
            if answer.status_code != 201:
                raise RuntimeError(f"registering a robot: {answer.status_code} {answer.body!r}")
            return str(answer.json()["token"])

    return list(await asyncio.gather(*(one(i) for i in range(n))))


def _ride(client: Wire, token: str, crid: str, *, at_hall: bool = False):
    body = {"client_request_id": crid, "origin": "0", "destination": "2", "at_hall": at_hall}
    return lambda: client.request("POST", "/api/v1/rides", token=token, body=body)


async def scenarios(url: str, admin: str) -> dict[str, Run]:
    runs: dict[str, Run] = {}
    client = Wire(url, connections=IN_FLIGHT)
    try:
        tokens = await _register(client, admin, 1071, "amr")
        burst, load, resend, probes = tokens[:50], tokens[50:1050], tokens[1050], tokens[1051:]

        runs["burst50"] = run = Run()
        await _many(run, [_ride(client, t, "b") for t in burst], in_flight=50)

        runs["rides1000"] = run = Run()
        answers = await _many(run, [_ride(client, t, "r") for t in load], IN_FLIGHT)
        ride_ids = [a.json()["id"] for a in answers if a is not None and a.status_code == 201]

        runs["reads1000"] = run = Run()
        reads = [
            (lambda: client.request("GET", "/api/v1/elevators", token=admin))
            if i % 2
            else (lambda i=i: client.request(
                "GET", f"/api/v1/rides/{ride_ids[i % len(ride_ids)]}", token=admin))
            for i in range(1000)
        ]  # fmt: skip
        await _many(run, reads, IN_FLIGHT)

        runs["resend20"] = run = Run()
        answers = await _many(run, [_ride(client, resend, "same")] * 20, in_flight=20)
        run.extra["rides"] = len({a.json()["id"] for a in answers if a and a.status_code < 300})

        waiting = 0
        for level, probe in zip(
            (10, 100, 1000), (probes[:7], probes[7:14], probes[14:21]), strict=True
        ):
            hall = [
                (lambda t=t, r=r: client.request(
                    "POST", f"/api/v1/rides/{r}/progress", token=t, body={"progress": "at_hall"}))
                for t, r in zip(load[waiting:level], ride_ids[waiting:level], strict=False)
            ]  # fmt: skip
            await _many(Run(), hall, IN_FLIGHT)
            waiting = level
            runs[f"assign@{level}"] = run = Run()
            for i, token in enumerate(probe):  # one at a time: the cost of one assignment
                await _timed(run, _ride(client, token, f"p{level}-{i}", at_hall=True))
    finally:
        await client.aclose()
    return runs


@contextlib.asynccontextmanager
async def postgres_database(admin_url: str) -> AsyncIterator[str]:
    """A new, empty database on the server of `admin_url` (its URL for the broker), dropped
    afterwards."""
    import asyncpg

    name = f"bench_{uuid.uuid4().hex[:10]}"
    connection = await asyncpg.connect(admin_url)
    try:
        await connection.execute(f'CREATE DATABASE "{name}"')
    finally:
        await connection.close()
    host = admin_url.split("://", 1)[1].rsplit("/", 1)[0]
    try:
        yield f"postgresql+asyncpg://{host}/{name}"
    finally:
        connection = await asyncpg.connect(admin_url)
        try:
            await connection.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        finally:
            await connection.close()


async def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--backends", default="sqlite,postgresql")
    parser.add_argument("--postgres-admin", default="postgresql://postgres@127.0.0.1:5432/postgres")
    args = parser.parse_args()
    results: dict[str, dict[str, Run]] = {}
    with tempfile.TemporaryDirectory() as folder:
        for backend in args.backends.split(","):
            async with contextlib.AsyncExitStack() as stack:
                if backend == "sqlite":
                    url = f"sqlite+aiosqlite:///{folder}/bench.db"
                else:
                    url = await stack.enter_async_context(postgres_database(args.postgres_admin))
                log = Path(folder) / f"serve-{backend}.log"
                broker, admin = await stack.enter_async_context(served(url, log))
                results[backend] = await scenarios(broker, admin)
    backends = list(results)
    header = " | ".join(f"{b} p50 ms | {b} p99 ms | {b} 5xx | {b} statuses" for b in backends)
    print(f"| scenario | {header} |")
    print("|---|" + "---|" * (4 * len(backends)))
    for name in results[backends[0]]:
        cells = []
        for b in backends:
            run = results[b][name]
            statuses = " ".join(f"{s}:{n}" for s, n in sorted(run.statuses.items()))
            cells += [f"{run.pct(0.5):.1f}", f"{run.pct(0.99):.1f}", str(run.errors_5xx), statuses]
        print(f"| {name} | {' | '.join(cells)} |")
    pairs = []
    for b in backends:
        r = results[b]
        pairs += [
            f"{b}_5xx={sum(run.errors_5xx for run in r.values())}",
            f"{b}_burst50_created={r['burst50'].statuses[201]}",
            f"{b}_rides_p99_ms={r['rides1000'].pct(0.99):.1f}",
            f"{b}_rides_per_s={len(r['rides1000'].latencies_ms) / r['rides1000'].seconds:.0f}",
            f"{b}_reads_p99_ms={r['reads1000'].pct(0.99):.1f}",
            f"{b}_resend_201={r['resend20'].statuses[201]}",
            f"{b}_resend_rides={r['resend20'].extra['rides']}",
            f"{b}_assign10_ms={r['assign@10'].pct(0.5):.1f}",
            f"{b}_assign1000_ms={r['assign@1000'].pct(0.5):.1f}",
        ]
    print(" ".join(pairs))


if __name__ == "__main__":
    asyncio.run(main())
