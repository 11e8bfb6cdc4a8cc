"""What the operators' dashboard reads and does over the REST API (docs/api.md): who a token
is, the building, the audit log, releasing a door hold, the waits per car, rides by time; and
the page itself, served at `/`. Real broker over HTTP, emulated cars over TCP."""

from __future__ import annotations

import uuid
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from broker.config import LiveSettings
from broker.live import RedisStore
from site_model import load_site

from .harness import emulated_site, make_token, running_broker, wait_for

SITE = load_site(Path(__file__).resolve().parents[2] / "examples/paper-building/site.yaml")


@pytest.fixture
async def broker(empty_database_url):
    async with (
        emulated_site(SITE) as (_, site),
        running_broker(empty_database_url, site) as running,
    ):
        yield running


@pytest.fixture
async def operator(broker):
    async with broker.client(await make_token(broker.database_url, role="operator")) as client:
        yield client


async def robot_token(operator, robot_id: str) -> str:
    answer = await operator.post("/api/v1/robots", json={"id": robot_id})
    assert answer.status_code == 201, answer.text
    return answer.json()["token"]


async def boarding_ride(broker, operator, robot_id: str = "amr-1") -> tuple[dict, str]:
    """A ride whose robot is told to enter at floor 2: the door of E1 is held for it."""
    token = await robot_token(operator, robot_id)

    async def connected():
        return (await operator.get("/api/v1/elevators/E1")).json()["health"] == "connected"

    await wait_for(connected)
    async with broker.client(token) as robot:
        body = {"client_request_id": "c1", "origin": "2", "destination": "0", "at_hall": True}
        ride = (await robot.post("/api/v1/rides", json=body)).json()
        seen = await robot.post(
            f"/api/v1/rides/{ride['id']}/observations", json={"observation": "door_open"}
        )
        assert seen.json()["state"] == "boarding", seen.text
    return seen.json(), token


async def test_me_names_the_token_and_its_role(broker, operator) -> None:
    me = await operator.get("/api/v1/me")
    assert me.json() == {"kind": "operator", "subject": "operator-user", "role": "operator"}
    token = await robot_token(operator, "amr-1")
    async with broker.client(token) as robot:
        assert (await robot.get("/api/v1/me")).json() == {
            "kind": "robot",
            "subject": "amr-1",
            "role": "robot",
        }
    async with broker.client() as anonymous:
        assert (await anonymous.get("/api/v1/me")).status_code == 401


async def test_the_site_gives_floors_bottom_up_and_the_cars_without_device_addresses(
    broker, operator
) -> None:
    site = (await operator.get("/api/v1/site")).json()
    assert site["name"] == SITE.name
    elevations = [f["elevation"] for f in site["floors"]]
    assert elevations == sorted(elevations)
    assert [f["name"] for f in site["floors"]] == ["-1", "0", "1", "2", "3"]
    assert [e["id"] for e in site["elevators"]] == [e.id for e in SITE.elevators]
    e1 = site["elevators"][0]
    assert e1["adapter"] == "tcp"
    assert "port" not in e1 and "host" not in e1
    assert "WP-E1" in site["floors"][1]["waypoints"]


async def test_releasing_the_door_hold_fails_the_robot_not_in_yet_and_is_audited(
    broker, operator
) -> None:
    ride, _ = await boarding_ride(broker, operator)
    car = (await operator.get("/api/v1/elevators/E1")).json()
    assert car["door_held"] is True
    [hold] = car["holds"]
    assert hold["ride_id"] == ride["id"]
    expires = datetime.fromisoformat(hold["expires_at"])
    assert timedelta(0) < expires - datetime.now(UTC) <= timedelta(seconds=10.5)

    viewer_token = await make_token(broker.database_url, role="viewer")
    async with broker.client(viewer_token) as viewer:
        refused = await viewer.post("/api/v1/elevators/E1/holds/release")
        assert refused.status_code == 403
        assert (await viewer.get("/api/v1/elevators/E1")).json()["door_held"] is True

    answer = await operator.post("/api/v1/elevators/E1/holds/release")
    assert answer.status_code == 200, answer.text
    assert answer.json()["door_held"] is False
    assert answer.json()["holds"] == []
    ended = (await operator.get(f"/api/v1/rides/{ride['id']}")).json()
    assert ended["state"] == "failed"
    assert ended["failure_reason"] == "operator:operator-user released the door hold"
    assert ended["history"][-1]["actor"] == "operator:operator-user"

    query = {"action": "elevator.release_holds"}
    audit = (await operator.get("/api/v1/audit", params=query)).json()
    assert [(a["actor"], a["target"], a["detail"]) for a in audit] == [
        ("operator:operator-user", "E1", {"rides": [ride["id"]]})
    ]
    unknown = await operator.post("/api/v1/elevators/E9/holds/release")
    assert unknown.status_code == 404


@pytest.mark.redis
async def test_the_live_store_shows_the_holds_as_the_api_does(empty_database_url) -> None:
    prefix = f"test-{uuid.uuid4().hex[:8]}"
    live = LiveSettings(redis_url="redis://127.0.0.1:6379/0", redis_prefix=prefix)
    reader = RedisStore("redis://127.0.0.1:6379/0", prefix=prefix)
    try:
        async with (
            emulated_site(SITE) as (_, site),
            running_broker(empty_database_url, site, live=live) as broker,
            broker.client(await make_token(broker.database_url, role="operator")) as operator,
        ):
            await boarding_ride(broker, operator)
            shown = (await operator.get("/api/v1/elevators/E1")).json()
            assert shown["holds"]

            async def mirrored():
                return (await reader.car("E1") or {}).get("holds") == shown["holds"]

            await wait_for(mirrored)
    finally:
        await reader._redis.delete(f"{prefix}:cars")
        await reader.aclose()


async def test_an_operators_cancel_and_mode_change_are_in_the_audit_log_newest_first(
    broker, operator
) -> None:
    token = await robot_token(operator, "amr-1")
    async with broker.client(token) as robot:
        body = {"client_request_id": "c1", "origin": "2", "destination": "0"}
        ride = (await robot.post("/api/v1/rides", json=body)).json()
    cancelled = await operator.post(
        f"/api/v1/rides/{ride['id']}/cancel", json={"reason": "blocked corridor"}
    )
    assert cancelled.json()["state"] == "cancelled"
    mode = await operator.put("/api/v1/elevators/E1/mode", json={"mode": "fire", "reason": "drill"})
    assert mode.status_code == 200

    viewer_token = await make_token(broker.database_url, role="viewer")
    async with broker.client(viewer_token) as viewer:
        log = (await viewer.get("/api/v1/audit")).json()
    assert [a["action"] for a in log] == ["elevator.mode", "ride.cancel", "robot.register"]
    assert log[1]["target"] == ride["id"]
    assert log[1]["detail"] == {"reason": "blocked corridor", "robot_id": "amr-1"}
    assert log[0]["detail"] == {"from": "normal", "to": "fire", "reason": "drill"}

    only = await operator.get("/api/v1/audit", params={"target": ride["id"]})
    assert [a["action"] for a in only.json()] == ["ride.cancel"]
    later = (datetime.now(UTC) + timedelta(minutes=1)).isoformat()
    assert (await operator.get("/api/v1/audit", params={"since": later})).json() == []
    page = (await operator.get("/api/v1/audit", params={"limit": 1, "offset": 1})).json()
    assert [a["action"] for a in page] == ["ride.cancel"]
    async with broker.client(token) as robot:
        assert (await robot.get("/api/v1/audit")).status_code == 403
    bad = await operator.get("/api/v1/audit", params={"since": "yesterday"})
    assert bad.status_code == 422
    assert bad.json()["error"]["fields"][0]["field"] == "since"


async def test_waits_per_car_come_from_the_stored_boardings(broker, operator) -> None:
    ride, _ = await boarding_ride(broker, operator)

    async def stored():
        return (await operator.get("/api/v1/stats/waits")).json()

    [wait] = await wait_for(stored)
    assert (wait["ride_id"], wait["robot_id"], wait["elevator_id"]) == (ride["id"], "amr-1", "E1")
    boarded = datetime.fromisoformat(wait["boarded_at"])
    requested = datetime.fromisoformat(wait["requested_at"])
    assert wait["wait_s"] == pytest.approx((boarded - requested).total_seconds(), abs=1e-3)
    assert wait["wait_s"] >= 0
    assert (await operator.get("/api/v1/stats/waits", params={"window_s": 10})).status_code == 422


async def test_rides_are_filtered_by_when_they_were_requested(broker, operator) -> None:
    token = await robot_token(operator, "amr-1")
    async with broker.client(token) as robot:
        body = {"client_request_id": "c1", "origin": "2", "destination": "0"}
        ride = (await robot.post("/api/v1/rides", json=body)).json()
    created = datetime.fromisoformat(ride["created_at"])
    around = {
        "since": (created - timedelta(seconds=1)).isoformat(),
        "until": (created + timedelta(seconds=1)).isoformat(),
    }
    assert [r["id"] for r in (await operator.get("/api/v1/rides", params=around)).json()] == [
        ride["id"]
    ]
    after = {"since": (created + timedelta(seconds=1)).isoformat()}
    assert (await operator.get("/api/v1/rides", params=after)).json() == []
    naive = await operator.get("/api/v1/rides", params={"since": "2026-01-01T00:00:00"})
    assert naive.status_code == 422


async def test_the_page_is_served_at_the_root_with_its_files(broker) -> None:
    async with broker.client() as anonymous:
        page = await anonymous.get("/")
        assert page.status_code == 200
        assert page.headers["content-type"].startswith("text/html")
        assert '<script type="module" src="assets/app.js"></script>' in page.text
        script = await anonymous.get("/assets/app.js")
        assert script.status_code == 200
        assert "javascript" in script.headers["content-type"]
        assert (await anonymous.get("/assets/nope.js")).status_code == 404
        assert (await anonymous.get("/assets/__init__.py")).status_code == 404  # only the page's
        # the API's own answers are unchanged by the page's routes
        assert (await anonymous.get("/api/v1/nope")).json()["error"]["code"] == "http_error"
