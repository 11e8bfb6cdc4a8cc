"""`bench/zenoh_floor.py` runs as its table says: the robots' side of the load benchmark
against an answering process of its own, both ways of answering (real zenoh sessions on
loopback, a second or two of load)."""

from __future__ import annotations

import sys

import pytest

from bench import zenoh_floor


async def test_a_few_robots_against_an_answer_at_once(capsys: pytest.CaptureFixture[str]) -> None:
    options = zenoh_floor.parse([
        "--robots", "20", "--sessions", "2", "--heartbeat-s", "0.2",
        "--warmup", "1", "--duration", "2",
    ])  # fmt: skip
    switch = sys.getswitchinterval()
    summary = await zenoh_floor.main(options)
    assert sys.getswitchinterval() == switch
    out = capsys.readouterr().out
    assert (summary["robots"], summary["sessions"]) == (20, 2)
    for mode in ("thread", "loop"):
        assert 0 < summary[f"{mode}_p50_ms"] <= summary[f"{mode}_p99_ms"], out
    rows = [line for line in out.splitlines() if line.startswith("| zenoh thread") or
            line.startswith("| asyncio loop")]  # fmt: skip
    assert len(rows) == 2, out
    # 20 robots, 5 queries a second each, 2 s: every one answered and measured (a few in flight)
    assert all(int(row.split("|")[2]) >= 150 for row in rows), out
    assert out.rstrip().splitlines()[-1].startswith("robots=20 sessions=2 thread_p50_ms=")
