"""The robot API over zenoh, as a robot without our client sees it: raw queries (payload
bytes, the token as attachment) to a real broker on loopback (multicast scouting off, free
ports), its car emulated over real TCP. Every refusal is an error reply with the REST code and
status, and changes nothing."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import pytest
import zenoh

from broker.cli import main
from site_model import keys, load_site

from .harness import emulated_site, free_port, make_token, running_broker, zenoh_on_free_port

SITE = load_site(Path(__file__).resolve().parents[2] / "examples/paper-building/site.yaml")
P = keys.api_prefix(SITE.name)


@pytest.fixture
async def broker(empty_database_url):
    async with (
        emulated_site(SITE) as (_, site),
        running_broker(empty_database_url, site, zenoh=zenoh_on_free_port()) as running,
    ):
        yield running


@pytest.fixture
def session(broker):
    config = {
        "mode": "client",
        "connect": {"endpoints": [broker.zenoh_endpoint]},
        "scouting": {"multicast": {"enabled": False}},
    }
    opened = zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
    yield opened
    opened.close()


async def ask(
    session: zenoh.Session, key: str, payload: bytes = b"", token: str | bytes | None = None
) -> tuple[bool, dict[str, Any]]:
    """One query: (success, the reply's JSON); exactly one reply."""

    def query() -> list[zenoh.Reply]:
        attachment = token.encode() if isinstance(token, str) else token
        return list(session.get(key, payload=payload, attachment=attachment, timeout=10.0))

    replies = await asyncio.to_thread(query)
    assert len(replies) == 1, replies
    reply = replies[0]
    if reply.ok is not None:
        return True, json.loads(reply.ok.payload.to_bytes())
    return False, json.loads(reply.err.payload.to_bytes())


def body(**fields: Any) -> bytes:
    return json.dumps(fields).encode()


async def test_requests_reads_and_heartbeats_answer_as_rest_does(broker, session) -> None:
    token = await make_token(broker.database_url, robot="amr-1")
    request = body(client_request_id="c-1", origin="2", destination="0")
    ok, first = await ask(session, f"{P}/rides/request", request, token)
    assert ok and first["created"] is True and first["ride"]["state"] == "queued"
    ride_id = first["ride"]["id"]
    ok, again = await ask(session, f"{P}/rides/request", request, token)
    assert ok and again["created"] is False and again["ride"]["id"] == ride_id
    ok, read = await ask(session, f"{P}/rides/{ride_id}", b"", token)
    assert ok and [t["to_state"] for t in read["ride"]["history"]] == ["requested", "queued"]
    ok, read = await ask(session, f"{P}/rides/{ride_id}", b"{}", token)
    assert ok and read["ride"]["id"] == ride_id
    ok, beat = await ask(session, f"{P}/robots/amr-1/heartbeat", b"", token)
    assert ok and beat["robot_id"] == "amr-1" and beat["active_ride"]["id"] == ride_id
    async with broker.client(token) as rest:  # the same ride over REST
        assert (await rest.get(f"/api/v1/rides/{ride_id}")).json() == read["ride"]
    ok, cancelled = await ask(session, f"{P}/rides/{ride_id}/cancel", body(reason="x"), token)
    assert ok and cancelled["ride"]["state"] == "cancelled"
    assert cancelled["ride"]["instruction"] == "abort"
    ok, late = await ask(session, f"{P}/rides/{ride_id}/progress", body(progress="at_hall"), token)
    assert not ok and (late["code"], late["status"], late["state"]) == (
        "illegal_transition", 409, "cancelled",
    )  # fmt: skip


async def test_every_refusal_is_an_error_reply_that_changes_nothing(broker, session) -> None:
    mine = await make_token(broker.database_url, robot="amr-1")
    other = await make_token(broker.database_url, robot="amr-2")
    viewer = await make_token(broker.database_url, role="viewer")
    ok, asked = await ask(
        session, f"{P}/rides/request", body(client_request_id="c", origin="2", destination="0"),
        mine,
    )  # fmt: skip
    ride_id = asked["ride"]["id"]
    ride = f"{P}/rides/{ride_id}"
    at_hall = body(progress="at_hall")
    new = body(client_request_id="n", origin="2", destination="0")
    refusals: list[tuple[str, bytes, str | bytes | None, str, int]] = [
        (f"{ride}/progress", at_hall, None, "unauthorized", 401),
        (f"{ride}/progress", at_hall, "feb_not-a-token", "unauthorized", 401),
        (f"{ride}/progress", at_hall, b"\xff\xfe", "unauthorized", 401),
        (f"{P}/rides/request", new, "feb_not-a-token", "unauthorized", 401),
        (f"{ride}/progress", at_hall, other, "forbidden", 403),
        (f"{ride}/cancel", b"{}", other, "forbidden", 403),
        (ride, b"", other, "forbidden", 403),
        (f"{P}/robots/amr-1/heartbeat", b"", other, "forbidden", 403),
        (f"{ride}/progress", at_hall, viewer, "forbidden", 403),  # only the ride's robot
        (f"{P}/rides/request", new, viewer, "forbidden", 403),
        (f"{ride}/progress", b'{"progress": "at_hall"', mine, "invalid_request", 422),
        (f"{ride}/progress", b"\xff not utf-8", mine, "invalid_request", 422),
        (f"{ride}/progress", b"[]", mine, "invalid_request", 422),
        (f"{ride}/progress", body(progress="flying"), mine, "invalid_request", 422),
        (f"{ride}/progress", body(progress="at_hall", x=1), mine, "invalid_request", 422),
        (f"{ride}/observations", body(observation="displacement", value="3"), mine,
         "invalid_request", 422),
        (f"{P}/rides/request", body(client_request_id="n", origin="2", destination="0",
                                    at_hall=1), mine, "invalid_request", 422),
        (f"{P}/rides/request", body(client_request_id="n", origin="2", destination="0",
                                    priority="3"), mine, "invalid_request", 422),
        (f"{P}/rides/request", b"", mine, "invalid_request", 422),
        (ride, body(x=1), mine, "invalid_request", 422),
        (f"{P}/rides/b@d", b"", mine, "invalid_request", 422),
        (f"{P}/rides/nope", b"", mine, "not_found", 404),
        (f"{P}/rides/nope/progress", at_hall, mine, "not_found", 404),
        (f"{ride}/progress", b"{" + b" " * (64 * 1024) + b"}", mine, "payload_too_large", 413),
        (f"{P}/rides/request/now", new, mine, "unknown_key", 404),
        (f"{P}/robots/amr-1", b"", mine, "unknown_key", 404),
        (f"{P}/elevators/E1", b"", mine, "unknown_key", 404),
    ]  # fmt: skip
    ok, before = await ask(session, ride, b"", mine)
    for key, payload, token, code, status in refusals:
        ok, error = await ask(session, key, payload, token)
        assert not ok and (error["code"], error["status"]) == (code, status), (key, error)
        assert isinstance(error["message"], str) and error["message"]
    _, after = await ask(session, ride, b"", mine)
    assert after == before  # nothing changed the ride...
    admin = await make_token(broker.database_url)
    async with broker.client(admin) as rest:  # ...and no ride was made
        assert [r["id"] for r in (await rest.get("/api/v1/rides")).json()] == [ride_id]
    ok, error = await ask(session, f"{ride}/progress", body(progress=1), mine)
    assert (
        error["message"] == "progress: Input should be 'at_hall', 'entered', 'exited' or 'crowded'"
    )
    assert error["fields"] == [
        {"loc": ["body", "progress"], "field": "progress", "message": error["message"][10:]}
    ]


async def test_wildcard_and_foreign_keys_are_refused(broker, session) -> None:
    token = await make_token(broker.database_url, robot="amr-1")
    ok, error = await ask(session, f"{P}/**", b"", token)
    assert not ok and error["code"] == "unknown_key"
    ok, error = await ask(session, f"{P}/rides/*", b"", token)
    assert not ok and error["code"] == "invalid_request"  # a pattern is not a ride id


async def test_a_burst_of_queries_is_answered_once_each_and_every_query_ends(
    broker, session
) -> None:
    """300 queries sent before the first reply is read (many arrive while the broker answers
    the ones before): each gets its own reply, and each query ends (its iteration
    stops at the broker's end of query, long before zenoh's 60 s timeout)."""
    tokens = [await make_token(broker.database_url, robot=f"amr-{n}") for n in range(6)]
    sent = []
    for i in range(300):
        robot = i % 6
        key = f"{P}/robots/amr-{robot}/heartbeat"
        if i % 50 == 7:  # a refusal among them: another robot's heartbeat
            key = f"{P}/robots/amr-{(robot + 1) % 6}/heartbeat"
        handler = session.get(key, attachment=tokens[robot].encode(), timeout=60.0)
        sent.append((key, handler))

    def replies() -> list[list[zenoh.Reply]]:
        return [list(handler) for _, handler in sent]

    answered = await asyncio.wait_for(asyncio.to_thread(replies), timeout=30)
    for (key, _), got in zip(sent, answered, strict=True):
        assert len(got) == 1, (key, got)
        robot = key.split("/")[-2]
        if got[0].ok is not None:
            assert json.loads(got[0].ok.payload.to_bytes())["robot_id"] == robot
        else:
            assert json.loads(got[0].err.payload.to_bytes())["code"] == "forbidden"
    assert sum(got[0].ok is None for got in answered) == 6


def test_serve_with_the_zenoh_port_taken_stops_with_one_line(
    empty_database_url, tmp_path, capsys, monkeypatch
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = {"mode": "peer", "listen": {"endpoints": [endpoint]},
              "scouting": {"multicast": {"enabled": False}}}  # fmt: skip
    holder = zenoh.open(zenoh.Config.from_json5(json.dumps(config)))
    try:
        monkeypatch.setenv("BROKER_ZENOH__LISTEN", json.dumps([endpoint]))
        from broker.config import get_settings

        get_settings.cache_clear()
        site = Path(__file__).resolve().parents[2] / "examples/paper-building/site.yaml"
        status = main(["serve", "--site", str(site), "--database-url", empty_database_url,
                       "--port", str(free_port())])  # fmt: skip
        get_settings.cache_clear()
    finally:
        holder.close()
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1, err
    assert "cannot open the zenoh session" in err and "Address already in use" in err
