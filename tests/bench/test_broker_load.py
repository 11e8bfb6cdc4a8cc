"""`bench/broker_load.py` runs as its table says: a small fleet, through a zenoh router, to
two replicas on PostgreSQL and Redis (the real processes; a few seconds of load: 8 s measured,
in which the 4 cars send 6-7 changed door states; in 4 s it was 0-2, and CI once saw none)."""

from __future__ import annotations

import sys

import pytest

from bench import broker_load


async def test_a_small_fleet_through_a_router_to_two_replicas(
    capsys: pytest.CaptureFixture[str],
) -> None:
    options = broker_load.parse([
        "--robots", "40", "--cars", "4", "--floors", "4", "--sessions", "2",
        "--heartbeat-s", "0.5", "--warmup", "2", "--duration", "8",
        "--replicas", "2", "--router",
    ])  # fmt: skip
    switch = sys.getswitchinterval()
    summary = await broker_load.main(options)
    assert sys.getswitchinterval() == switch  # the load generator's own, restored
    out = capsys.readouterr().out
    assert summary["errors"] == 0, out
    assert (summary["robots"], summary["cars"], summary["replicas"]) == (40, 4, 2)
    assert summary["zenoh_via"] == "router"
    # 20 robots over zenoh beating twice a second: every heartbeat measured is answered
    assert summary["requests_per_s"] >= 30, out
    assert summary["zenoh_p99_ms"] > 0 and summary["event_p99_ms"] > 0, out
    assert summary["reference_ms"] > 0 and 0 <= summary["steal_pct"] <= 100
    assert "- the emulated cars (their own process" in out
    assert "- broker 0 (the arbiter): CPU" in out and "- zenoh router" in out
    assert out.rstrip().splitlines()[-1].startswith("robots=40 cars=4 replicas=2 ")
