"""Benchmark: the floor under `bench/broker_load.py`'s zenoh figures on this machine.

The same robots' side (`--robots` robots on `--sessions` client sessions, a heartbeat query
every `--heartbeat-s` seconds each, jittered, every reply stamped on zenoh's thread by
`broker_load.StampedSession` with the same switch interval) against a queryable that answers
at once with a heartbeat-sized reply, in a process of its own, twice:

- ``zenoh thread``: the reply made on the zenoh thread that took the query;
- ``asyncio loop``: the query handed to an asyncio loop and answered there, as the broker
  hands its queries over (`broker/robot_api/transport.py`), with nothing else on that loop.

What `broker_load.py` measures above these rows is the broker's own work and the machine
shared with it (the broker, the emulated cars, PostgreSQL). The last line is key=value pairs.

    python bench/zenoh_floor.py [--robots 1000] [--sessions 20] [--duration 40]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import sys
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: python bench/zenoh_floor.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import zenoh

from bench.api_load import free_port
from bench.broker_load import ROOT, SITE_NAME, Figures, ProcStat, StampedSession, _pct
from site_model import keys

REPLY = json.dumps(
    {"robot_id": "amr-0000", "lease_expires_at": "2026-12-23T00:00:00.000000Z", "active_ride": None}
).encode()
MODES = {"thread": "zenoh thread", "loop": "asyncio loop"}


def _config(**settings: Any) -> zenoh.Config:
    return zenoh.Config.from_json5(
        json.dumps({"scouting": {"multicast": {"enabled": False}}, **settings})
    )


def serve(endpoint: str, mode: str) -> None:
    """The answering process: a peer listening on `endpoint`, one queryable on the API's keys."""
    session = zenoh.open(_config(mode="peer", listen={"endpoints": [endpoint]}))

    def answer(query: zenoh.Query) -> None:
        query.reply(query.key_expr, REPLY)
        query.drop()

    prefix = f"{keys.api_prefix(SITE_NAME)}/**"
    loop = asyncio.new_event_loop()
    if mode == "thread":
        session.declare_queryable(prefix, answer)
    else:
        session.declare_queryable(prefix, lambda query: loop.call_soon_threadsafe(answer, query))
    print("ready", flush=True)  # the robots may connect
    loop.run_forever()


def _settle(done: asyncio.Future[None]) -> None:
    if not done.done():  # the first reply
        done.set_result(None)


async def robots(options: argparse.Namespace, endpoint: str) -> tuple[list[float], float]:
    """The robots' round trips (ms, stamped on zenoh's threads) and this process's CPU."""
    figures, measuring = Figures(), [False]
    config = _config(mode="client", connect={"endpoints": [endpoint]})
    sessions = [
        StampedSession(zenoh.open(config), figures, measuring) for _ in range(options.sessions)
    ]
    loop = asyncio.get_running_loop()

    async def robot(n: int) -> None:
        session = sessions[n % len(sessions)]
        key = f"{keys.api_prefix(SITE_NAME)}/robots/amr-{n:04d}/heartbeat"
        await asyncio.sleep(random.Random(n).uniform(0, options.heartbeat_s))
        while True:
            done = loop.create_future()

            def on_reply(_: zenoh.Reply, done: asyncio.Future[None] = done) -> None:
                loop.call_soon_threadsafe(_settle, done)

            session.get(key, zenoh.handlers.Callback(on_reply), payload=b"")
            await done
            await asyncio.sleep(options.heartbeat_s)

    tasks = [asyncio.create_task(robot(n)) for n in range(options.robots)]
    try:
        await asyncio.sleep(options.warmup)
        me = ProcStat(os.getpid())
        start = me.cpu_s()
        measuring[0] = True
        await asyncio.sleep(options.duration)
        measuring[0] = False
        cpu = (me.cpu_s() - start) / options.duration
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        for session in sessions:
            session.close()
    return figures.wire_all(), cpu


async def measure(options: argparse.Namespace) -> dict[str, Any]:
    rows, summary = [], {"robots": options.robots, "sessions": options.sessions}
    for mode, label in MODES.items():
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        server = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "bench.zenoh_floor", "--serve", endpoint, "--mode", mode,
            cwd=ROOT, stdout=asyncio.subprocess.PIPE,
        )  # fmt: skip
        try:
            assert server.stdout is not None
            async with asyncio.timeout(60):  # its session opened, its queryable declared
                if await server.stdout.readline() != b"ready\n":
                    raise RuntimeError(f"the answering process did not start ({label})")
            times, cpu = await robots(options, endpoint)
        finally:
            if server.returncode is None:
                server.terminate()
            await server.wait()
        if not times:
            raise RuntimeError(f"no reply measured ({label})")
        p50, p99 = _pct(times, 0.5), _pct(times, 0.99)
        per_s = len(times) / options.duration
        rows.append(f"| {label} | {len(times)} | {per_s:.0f} | {p50:.2f} | {p99:.2f} "
                    f"| {max(times):.2f} | {cpu * 100:.0f} % |")  # fmt: skip
        summary |= {f"{mode}_p50_ms": round(p50, 2), f"{mode}_p99_ms": round(p99, 2)}
    print(f"\n### the robots' side of bench/broker_load.py: {options.robots} robots on "
          f"{options.sessions} sessions, a heartbeat every {options.heartbeat_s} s, against an "
          f"answer at once; {options.duration:.0f} s measured each\n")  # fmt: skip
    print("| answered on | queries | per s | p50 ms | p99 ms | max ms | robots' CPU |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    print(" ".join(f"{k}={v}" for k, v in summary.items()))
    return summary


async def main(options: argparse.Namespace) -> dict[str, Any]:
    previous = sys.getswitchinterval()  # as broker_load's robots run
    sys.setswitchinterval(options.switch_interval_ms / 1000)
    try:
        return await measure(options)
    finally:
        sys.setswitchinterval(previous)


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", type=int, default=1000)
    parser.add_argument("--sessions", type=int, default=20)
    parser.add_argument("--heartbeat-s", type=float, default=2.5)
    parser.add_argument("--warmup", type=float, default=8.0)
    parser.add_argument("--duration", type=float, default=40.0)
    parser.add_argument("--switch-interval-ms", type=float, default=0.5)
    parser.add_argument("--serve", metavar="ENDPOINT", help=argparse.SUPPRESS)
    parser.add_argument("--mode", choices=MODES, default="loop", help=argparse.SUPPRESS)
    return parser.parse_args(argv)


if __name__ == "__main__":
    parsed = parse()
    if parsed.serve:
        serve(parsed.serve, parsed.mode)
    else:
        asyncio.run(main(parsed))
