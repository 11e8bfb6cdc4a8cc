"""What a request reads: the rides table only when it may hold the request (`PairFilter` never
says "not stored" of a stored pair, and a re-sent request of an ended ride gets that ride, in
the broker that took it and in one restarted on its database), and no token it issued."""

from __future__ import annotations

import random
from pathlib import Path

from broker.rides.requests import PairFilter
from site_model import load_site

from .harness import emulated_site, make_token, running_broker

SITE = load_site(Path(__file__).resolve().parents[2] / "examples/paper-building/site.yaml")


def _pairs(rng: random.Random, n: int) -> list[tuple[str, str]]:
    return [(f"amr-{rng.randrange(1000)}", f"mission-{rng.getrandbits(48):x}") for _ in range(n)]


def test_the_filter_never_forgets_a_pair_and_rarely_claims_one() -> None:
    rng = random.Random(7)
    seen = PairFilter(capacity=20_000)
    added, others = _pairs(rng, 20_000), _pairs(rng, 20_000)
    for pair in added:
        seen.add(pair)
    assert all(pair in seen for pair in added)
    claimed = sum(pair in seen for pair in others if pair not in set(added))
    assert claimed / len(others) < 0.015  # 0.8 % expected for a full segment
    assert ("amr-1", "x") not in PairFilter()  # an empty filter holds nothing
    assert "amr-1" not in seen


def test_the_filter_grows_past_its_capacity_without_forgetting() -> None:
    rng = random.Random(8)
    seen = PairFilter(capacity=1_000)
    added = _pairs(rng, 5_500)  # six segments
    for pair in added + added:  # each re-sent once: the second changes nothing
        seen.add(pair)
    # a pair it claimed already (a false positive) is not added either
    assert 5_300 <= len(seen) <= 5_500
    assert all(pair in seen for pair in added)
    others = _pairs(rng, 5_000)
    assert sum(pair in seen for pair in others) / len(others) < 0.06  # about 6 x 0.8 %


async def test_a_new_request_reads_nothing_and_a_resent_ended_one_gets_its_ride(
    empty_database_url,
) -> None:
    body = {"client_request_id": "mission-1", "origin": "2", "destination": "0"}
    async with emulated_site(SITE) as (_, site):
        async with running_broker(empty_database_url, site) as broker:
            token = await make_token(empty_database_url, robot="amr-1")
            requests = broker.app.state.engine._requests
            assert requests.filled
            async with broker.client(token) as robot:
                ride = (await robot.post("/api/v1/rides", json=body)).json()
                assert requests.reads == 0  # a new pair: the table was not read
                cancel = await robot.post(
                    f"/api/v1/rides/{ride['id']}/cancel", json={"reason": "aborted"}
                )
                assert cancel.json()["state"] == "cancelled"
                again = await robot.post("/api/v1/rides", json=body)
                assert again.status_code == 200, again.text
                assert (again.json()["id"], again.json()["state"]) == (ride["id"], "cancelled")
                assert requests.reads == 1  # the ended ride, from the table
                other = await robot.post(
                    "/api/v1/rides", json={**body, "client_request_id": "mission-2"}
                )
                assert other.status_code == 201
                assert requests.reads == 1
        # restarted on the same database: the filter is filled from the table
        async with running_broker(empty_database_url, site, migrate=False) as broker:
            async with broker.client(token) as robot:
                again = await robot.post("/api/v1/rides", json=body)
                assert again.status_code == 200, again.text
                assert (again.json()["id"], again.json()["state"]) == (ride["id"], "cancelled")
                conflict = await robot.post("/api/v1/rides", json={**body, "destination": "3"})
                assert conflict.status_code == 409
            assert broker.app.state.engine._requests.reads >= 1


async def test_a_robot_registered_here_is_not_looked_up_on_its_first_request(
    empty_database_url,
) -> None:
    """A token the broker issues is known to it at once; one issued elsewhere (the command
    line) is looked up on its first use, then cached."""
    async with (
        emulated_site(SITE) as (_, site),
        running_broker(empty_database_url, site) as broker,
    ):
        admin = await make_token(empty_database_url)
        authenticator = broker.app.state.authenticator
        async with broker.client(admin) as operator:
            created = await operator.post("/api/v1/robots", json={"id": "amr-7"})
            assert created.status_code == 201, created.text
        looked_up = authenticator.lookups  # the admin's token, from the command line
        assert looked_up >= 1
        async with broker.client(created.json()["token"]) as robot:
            me = await robot.get("/api/v1/me")
            assert me.json() == {"kind": "robot", "subject": "amr-7", "role": "robot"}
            ride = await robot.post(
                "/api/v1/rides",
                json={"client_request_id": "m-1", "origin": "2", "destination": "0"},
            )
            assert ride.status_code == 201, ride.text
        assert authenticator.lookups == looked_up  # issued here: never looked up
        other = await make_token(empty_database_url, robot="amr-8")
        async with broker.client(other) as robot:
            assert (await robot.get("/api/v1/me")).status_code == 200
            assert (await robot.get("/api/v1/me")).status_code == 200
        assert authenticator.lookups == looked_up + 1
