"""Bad input at the API's boundary, on both databases: each gets a precise 4xx naming what is
wrong, never a 5xx, and changes nothing (the cases a client written from the docs met)."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from site_model import load_site

from .harness import emulated_site, make_token, running_broker

SITE = load_site(Path(__file__).resolve().parents[2] / "examples/paper-building/site.yaml")
RIDE = {"client_request_id": "a", "origin": "2", "destination": "0"}


@pytest.fixture
async def api(empty_database_url):
    async with (
        emulated_site(SITE) as (_, site),
        running_broker(empty_database_url, site) as broker,
        broker.client(await make_token(broker.database_url)) as admin,
    ):
        answer = await admin.post("/api/v1/robots", json={"id": "amr-1"})
        async with broker.client(answer.json()["token"]) as robot:
            yield broker, admin, robot


def _invalid(answer, field: str) -> None:
    assert answer.status_code == 422, answer.text
    error = answer.json()["error"]
    assert error["code"] == "invalid_request"
    assert field in [f["field"] for f in error["fields"]], error


async def test_numbers_and_booleans_are_strict_and_bounded(api) -> None:
    _, admin, robot = api
    _invalid(await robot.post("/api/v1/rides", json={**RIDE, "priority": True}), "priority")
    _invalid(await robot.post("/api/v1/rides", json={**RIDE, "at_hall": "yes"}), "at_hall")
    _invalid(await robot.post("/api/v1/rides", json={**RIDE, "footprint_m2": "1"}), "footprint_m2")
    too_far = await admin.get("/api/v1/rides", params={"offset": 2**63})
    _invalid(too_far, "offset")
    assert (await admin.get("/api/v1/rides")).json() == []  # nothing was made


@pytest.mark.parametrize(
    "where", ["client_request_id", "reason", "name", "path", "query", "mode_reason"]
)
async def test_a_nul_character_anywhere_is_refused_with_the_field(api, where: str) -> None:
    _, admin, robot = api
    match where:
        case "client_request_id":
            answer = await robot.post("/api/v1/rides", json={**RIDE, where: "a\u0000b"})
        case "reason":
            ride = (await robot.post("/api/v1/rides", json=RIDE)).json()
            answer = await robot.post(
                f"/api/v1/rides/{ride['id']}/cancel", json={"reason": "a\u0000b"}
            )
            assert (await robot.get(f"/api/v1/rides/{ride['id']}")).json()["state"] != "cancelled"
        case "name":
            answer = await admin.post("/api/v1/robots", json={"id": "amr-2", "name": "a\u0000"})
            where = "name"
        case "path":
            answer = await admin.get("/api/v1/rides/a%00b")
            where = "ride_id"
        case "query":
            answer = await admin.get("/api/v1/rides", params={"robot_id": "a\u0000"})
            where = "robot_id"
        case _:
            answer = await admin.put(
                "/api/v1/elevators/E1/mode", json={"mode": "normal", "reason": "x\u0000"}
            )
            where = "reason"
    _invalid(answer, where)


async def test_a_body_that_is_not_json_or_too_large_is_a_client_error(api) -> None:
    _, _, robot = api
    headers = {"content-type": "application/json"}
    _invalid(await robot.post("/api/v1/rides", content=b'{"a": "\xff"}', headers=headers), "body")
    deep = b"[" * 100_000 + b"]" * 100_000  # past the parser's depth, and over 64 KiB
    assert (await robot.post("/api/v1/rides", content=deep, headers=headers)).status_code == 413
    nested = b"[" * 5_000 + b"]" * 5_000  # past the parser's depth, under 64 KiB
    _invalid(await robot.post("/api/v1/rides", content=nested, headers=headers), "body")


async def test_the_document_and_the_answers_agree(api) -> None:
    broker, _, _ = api
    async with broker.client() as anonymous:
        spec = (await anonymous.get("/openapi.json")).json()
        options = await anonymous.options("/api/v1/rides")
    assert "HTTPBearer" in spec["components"]["securitySchemes"]
    create = spec["paths"]["/api/v1/rides"]["post"]
    assert {"401", "403", "404", "409", "422", "503"} <= set(create["responses"])
    assert create["security"] == [{"HTTPBearer": []}]
    assert options.status_code == 405
    assert options.headers["allow"] == "GET, POST"
    async with broker.client(await make_token(broker.database_url, role="viewer")) as viewer:
        unknown = await viewer.post("/api/v1/rides/no-such-ride/cancel", json={})
    assert unknown.status_code == 404  # for every caller, as the doc says


async def test_an_authorization_header_must_be_exactly_bearer_and_the_token(api) -> None:
    broker, _, robot = api
    token = robot.headers["authorization"].removeprefix("Bearer ")
    for header in (f"Bearer  {token}", f"Bearer {token} x", f"Bearer\t{token}", f"Token {token}"):
        async with broker.client() as client:
            answer = await client.get("/api/v1/elevators", headers={"Authorization": header})
        assert answer.status_code == 401, header
    assert (await robot.get("/api/v1/elevators")).status_code == 200


def test_server_errors_are_logged_once_a_second_per_code_with_a_count(caplog) -> None:
    from broker.errors import _Throttled

    now = [100.0]
    log = _Throttled(logging.getLogger("broker.api.test"), period_s=1.0, clock=lambda: now[0])
    with caplog.at_level(logging.WARNING, logger="broker.api.test"):
        for _ in range(5):
            log.note("storage_unavailable", "POST /api/v1/rides")
        log.note("no_arbiter", "GET /api/v1/rides")
        now[0] += 1.0
        log.note("storage_unavailable", "GET /api/v1/elevators")
    assert [r.getMessage() for r in caplog.records] == [
        "answered storage_unavailable to POST /api/v1/rides",
        "answered no_arbiter to GET /api/v1/rides",
        "answered storage_unavailable to GET /api/v1/elevators (and 4 more since the last line)",
    ]
