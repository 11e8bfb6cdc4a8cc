"""A fleet asking at once, over real HTTP, on both databases: fifty robots registered at once
and then posting rides at the same moment all get their ride; twenty re-sends of one request
make one ride, twenty registrations of one robot one robot; reads while rides are being made
answer. No answer may be a 5xx (the figures are in bench/api_load.py)."""

from __future__ import annotations

import asyncio
from pathlib import Path

from sqlalchemy import func, select

from broker.auth.models import CredentialRow
from broker.db import create_engine
from site_model import load_site

from .harness import emulated_site, make_token, running_broker

SITE = load_site(Path(__file__).resolve().parents[2] / "examples/paper-building/site.yaml")
ROBOTS = 50


async def test_fifty_robots_asking_at_once_all_get_their_ride(empty_database_url) -> None:
    async with emulated_site(SITE) as (_, site), running_broker(empty_database_url, site) as b:
        admin = await make_token(b.database_url)
        async with b.client(admin) as operator:

            async def register(i: int) -> str:
                answer = await operator.post(
                    "/api/v1/robots", json={"id": f"amr-{i}", "footprint_m2": 0.3}
                )
                assert answer.status_code == 201, answer.text
                return str(answer.json()["token"])

            tokens = await asyncio.gather(*(register(i) for i in range(ROBOTS + 1)))
            twins = await asyncio.gather(
                *(operator.post("/api/v1/robots", json={"id": "twin"}) for _ in range(20))
            )
            assert sorted(a.status_code for a in twins) == [201] + [409] * 19, [
                a.text for a in twins
            ]
            clients = [b.client(token) for token in tokens]
            try:
                body = {"client_request_id": "r", "origin": "0", "destination": "2"}
                answers = await asyncio.gather(
                    *(c.post("/api/v1/rides", json=body) for c in clients[:ROBOTS]),
                    *(operator.get("/api/v1/elevators") for _ in range(ROBOTS)),
                )
                rides, reads = answers[:ROBOTS], answers[ROBOTS:]
                assert [a.status_code for a in rides] == [201] * ROBOTS, [a.text for a in rides]
                assert len({a.json()["id"] for a in rides}) == ROBOTS
                assert [a.status_code for a in reads] == [200] * ROBOTS

                same = {"client_request_id": "once", "origin": "2", "destination": "0"}
                resent = await asyncio.gather(
                    *(clients[ROBOTS].post("/api/v1/rides", json=same) for _ in range(20))
                )
                assert sorted(a.status_code for a in resent) == [200] * 19 + [201]
                assert len({a.json()["id"] for a in resent}) == 1
            finally:
                for client in clients:
                    await client.aclose()
            listed = await operator.get("/api/v1/rides", params={"limit": 1000})
            assert len(listed.json()) == ROBOTS + 1  # and each is stored
    engine = create_engine(b.database_url)
    try:
        async with engine.connect() as connection:
            count = select(func.count()).where(CredentialRow.subject == "twin")
            assert (await connection.execute(count)).scalar_one() == 1
    finally:
        await engine.dispose()
