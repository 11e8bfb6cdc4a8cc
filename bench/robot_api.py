"""Benchmark: robots over zenoh, against the real `elevator-broker serve --emulate` process.

The broker runs the example building (SQLite in a temporary folder, its zenoh peer on a free
loopback port); this process runs N robots, each its own `BrokerLink` (a zenoh client
session), as a fleet's robots would:

- `request`: every robot asks for a ride at once (N queries in flight);
- `read`: every robot reads its ride (with history) `--reads` times, all at once;
- `heartbeat`: every robot heartbeats at once.

    python bench/robot_api.py [--robots 50] [--reads 5]

Prints a table (count, errors, p50, p99, max in ms, queries/s) and a key=value line.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Awaitable, Callable
from pathlib import Path

if __package__ in (None, ""):  # run as a script: python bench/robot_api.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.api_load import free_port, run_cli
from robot_agent.link import BrokerLink, BrokerUnreachable, LinkError

ROOT = Path(__file__).resolve().parents[1]
SITE = ROOT / "examples/paper-building/site.yaml"


async def _timed(calls: list[Callable[[], Awaitable[object]]]) -> tuple[list[float], int, float]:
    async def one(call: Callable[[], Awaitable[object]]) -> float | None:
        start = time.perf_counter()
        try:
            await call()
        except LinkError:
            return None
        return (time.perf_counter() - start) * 1000

    start = time.perf_counter()
    results = await asyncio.gather(*(one(c) for c in calls))
    wall = time.perf_counter() - start
    times = sorted(t for t in results if t is not None)
    return times, len(results) - len(times), wall


def _row(name: str, times: list[float], errors: int, wall: float) -> str:
    def pct(q: float) -> float:
        return times[min(len(times) - 1, int(q * len(times)))] if times else float("nan")

    rate = len(times) / wall if wall else 0.0
    return (
        f"{name:<10} {len(times) + errors:>6} {errors:>6} {pct(0.5):>8.1f} {pct(0.99):>8.1f} "
        f"{(times[-1] if times else float('nan')):>8.1f} {rate:>9.0f}"
    )


async def main(robots: int, reads: int) -> None:
    folder = tempfile.mkdtemp(prefix="bench-robot-api-")
    url = f"sqlite+aiosqlite:///{folder}/broker.db"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {
        **os.environ,
        "BROKER_LEASES__TTL_S": "300",
        "BROKER_EMULATOR__PEOPLE_RATE": "0",
        "BROKER_ZENOH__LISTEN": f'["{endpoint}"]',
    }
    run_cli("migrate", "--database-url", url, env=env)
    names = [f"amr-{i}" for i in range(robots)]
    tokens = [
        run_cli("token", "create", "--robot", n, "--database-url", url, env=env) for n in names
    ]
    log = Path(folder) / "serve.log"
    process = subprocess.Popen(  # noqa: ASYNC220  (started once, before any load)
        [sys.executable, "-m", "broker.cli", "serve", "--site", str(SITE), "--emulate",
         "--database-url", url, "--port", str(free_port())],
        env=env, stdout=subprocess.DEVNULL, stderr=log.open("w"),
    )  # fmt: skip
    links: list[BrokerLink] = []
    try:
        first = None
        for _ in range(300):  # until the broker's session listens and its queryable answers
            try:
                first = first or await BrokerLink.open(
                    "paper-building", tokens[0], connect=[endpoint], robot_id=names[0]
                )
                await first.heartbeat()
                break
            except BrokerUnreachable:
                await asyncio.sleep(0.1)
        else:
            raise RuntimeError(f"the broker did not come up (see {log})")
        links.append(first)
        links += await asyncio.gather(
            *(BrokerLink.open("paper-building", t, connect=[endpoint], robot_id=n)
              for n, t in zip(names[1:], tokens[1:], strict=True))
        )  # fmt: skip
        print(f"{robots} robots over zenoh, one client session each; broker: serve --emulate")
        print(f"{'scenario':<10} {'count':>6} {'errors':>6} {'p50 ms':>8} {'p99 ms':>8} "
              f"{'max ms':>8} {'per s':>9}")  # fmt: skip
        asked = [lambda link=link: link.request_ride("bench", "0", "3") for link in links]
        times, errors, wall = await _timed(asked)
        print(_row("request", times, errors, wall))
        figures = {"request_p99_ms": times[-1] if times else None, "request_errors": errors}
        rides = [(await link.request_ride("bench", "0", "3"))[0].id for link in links]
        read = [
            lambda link=link, ride=ride: link.ride(ride)
            for link, ride in zip(links, rides, strict=True)
            for _ in range(reads)
        ]
        times, errors, wall = await _timed(read)
        print(_row("read", times, errors, wall))
        figures |= {"read_p99_ms": round(times[int(0.99 * (len(times) - 1))], 1),
                    "read_errors": errors}  # fmt: skip
        times, errors, wall = await _timed([link.heartbeat for link in links])
        print(_row("heartbeat", times, errors, wall))
        figures["heartbeat_errors"] = errors
        print(" ".join(f"{k}={v if not isinstance(v, float) else round(v, 1)}"
                       for k, v in figures.items()))  # fmt: skip
    finally:
        await asyncio.gather(*(link.aclose() for link in links))
        process.terminate()
        process.wait(timeout=30)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", type=int, default=50)
    parser.add_argument("--reads", type=int, default=5)
    options = parser.parse_args()
    asyncio.run(main(options.robots, options.reads))
