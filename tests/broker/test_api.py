"""The REST API over real HTTP, on SQLite and PostgreSQL, against emulated cars over TCP."""

from __future__ import annotations

import asyncio
import json
import uuid
from pathlib import Path

import pytest
from sqlalchemy import select

from broker.audit.models import AuditRow
from broker.config import LiveSettings
from broker.db import create_engine, create_sessionmaker
from broker.live import RedisStore
from site_model import load_site

from .harness import emulated_site, make_token, running_broker, wait_for

SITE = load_site(Path(__file__).resolve().parents[2] / "examples/paper-building/site.yaml")


@pytest.fixture
async def broker(empty_database_url):
    async with (
        emulated_site(SITE) as (emulator, site),
        running_broker(empty_database_url, site) as running,
    ):
        running.emulator = emulator
        yield running


@pytest.fixture
async def admin(broker):
    async with broker.client(await make_token(broker.database_url)) as client:
        yield client


async def register(admin, robot_id: str, footprint: float = 0.5) -> str:
    answer = await admin.post("/api/v1/robots", json={"id": robot_id, "footprint_m2": footprint})
    assert answer.status_code == 201, answer.text
    return answer.json()["token"]


async def connected(admin, elevator_id="E1"):
    answer = await admin.get(f"/api/v1/elevators/{elevator_id}")
    return answer.json()["health"] == "connected"


async def test_health_and_openapi(broker) -> None:
    async with broker.client() as anonymous:
        assert (await anonymous.get("/healthz")).json() == {"status": "ok"}
        ready = await anonymous.get("/readyz")
        assert ready.status_code == 200
        assert ready.json()["checks"] == {"database": "ok", "live_store": "ok", "engine": "ok"}
        spec = (await anonymous.get("/openapi.json")).json()
        assert "/api/v1/rides" in spec["paths"]


async def test_authentication_and_roles(broker, admin) -> None:
    async with broker.client() as anonymous:
        answer = await anonymous.get("/api/v1/elevators")
        assert answer.status_code == 401
        assert answer.headers["www-authenticate"] == "Bearer"
        assert answer.json()["error"]["code"] == "unauthorized"
    async with broker.client("feb_not-a-token") as wrong:
        assert (await wrong.get("/api/v1/elevators")).status_code == 401
    viewer_token = await make_token(broker.database_url, role="viewer")
    async with broker.client(viewer_token) as viewer:
        assert (await viewer.get("/api/v1/elevators")).status_code == 200
        answer = await viewer.put("/api/v1/elevators/E1/mode", json={"mode": "operator_hold"})
        assert answer.status_code == 403
    robot_token = await register(admin, "amr-1")
    async with broker.client(robot_token) as robot:
        assert (await robot.get("/api/v1/robots")).status_code == 403
        assert (await robot.post("/api/v1/robots/amr-2/heartbeat")).status_code == 403


async def test_a_ride_requested_over_http_is_queued_assigned_and_idempotent(broker, admin) -> None:
    token = await register(admin, "amr-1")
    await wait_for(lambda: connected(admin))
    body = {
        "client_request_id": "mission-7/leg-1",
        "origin": "2",
        "destination": "0",
        "at_hall": True,
    }
    async with broker.client(token) as robot:
        first = await robot.post("/api/v1/rides", json=body)
        assert first.status_code == 201, first.text
        ride = first.json()
        assert ride["state"] == "car_called"
        assert ride["elevator_id"] == "E1"
        assert ride["instruction"] == "wait_at_hall"
        again = await robot.post("/api/v1/rides", json=body)
        assert again.status_code == 200
        assert again.json()["id"] == ride["id"]
        conflict = await robot.post("/api/v1/rides", json={**body, "destination": "3"})
        assert conflict.status_code == 409
        busy = await robot.post("/api/v1/rides", json={**body, "client_request_id": "other"})
        assert busy.status_code == 409
        assert busy.json()["error"]["code"] == "robot_busy"
        detail = (await robot.get(f"/api/v1/rides/{ride['id']}")).json()
        assert [t["to_state"] for t in detail["history"]] == [
            "requested",
            "queued",
            "assigned",
            "car_called",
        ]
        illegal = await robot.post(
            f"/api/v1/rides/{ride['id']}/progress", json={"progress": "exited"}
        )
        assert illegal.status_code == 409
        assert illegal.json()["error"]["state"] == "car_called"
    car_view = (await admin.get("/api/v1/elevators/E1")).json()
    assert car_view["pressed_floors"] == ["2"]
    assert car_view["phase"] == "travelling"
    queue = (await admin.get("/api/v1/elevators/E1/queue")).json()
    assert queue["plan"][0] == {"floor": "2", "pickups": [ride["id"]], "dropoffs": []}
    assert [r["id"] for r in queue["rides"]] == [ride["id"]]
    # the broker pressed floor 2 on the emulated device over TCP
    car = broker.emulator.cars["E1"].car
    await wait_for(lambda: _true("2" in car.lit_floors or car.level_floor == "2"))
    other = await register(admin, "amr-2")
    async with broker.client(other) as intruder:
        assert (await intruder.get(f"/api/v1/rides/{ride['id']}")).status_code == 403
        assert (await intruder.get("/api/v1/rides/nope")).status_code == 404


async def _true(value):
    return value


async def test_bad_input_is_refused_with_the_field_named(broker, admin) -> None:
    token = await register(admin, "amr-1")
    async with broker.client(token) as robot:
        missing = await robot.post("/api/v1/rides", json={"client_request_id": "x", "origin": "2"})
        assert missing.status_code == 422
        assert [f["field"] for f in missing.json()["error"]["fields"]] == ["destination"]
        unknown = await robot.post(
            "/api/v1/rides", json={"client_request_id": "x", "origin": "2", "destination": "7"}
        )
        assert unknown.status_code == 422
        assert unknown.json()["error"]["code"] == "unknown_floor"
        extra = await robot.post(
            "/api/v1/rides",
            json={"client_request_id": "x", "origin": "2", "destination": "0", "speed": 9},
        )
        assert extra.status_code == 422
        garbage = await robot.post(
            "/api/v1/rides", content=b"{not json", headers={"content-type": "application/json"}
        )
        assert garbage.status_code == 422
    answer = await admin.post(
        "/api/v1/rides", json={"client_request_id": "x", "origin": "2", "destination": "0"}
    )
    assert answer.status_code == 422
    assert answer.json()["error"]["fields"][0]["field"] == "robot_id"
    assert (await admin.get("/api/v1/elevators/E9")).status_code == 404
    assert (await admin.put("/api/v1/elevators/E1/mode", json={"mode": "party"})).status_code == 422


async def test_out_of_service_fails_waiting_rides_with_the_reason_and_is_audited(
    broker, admin
) -> None:
    token = await register(admin, "amr-1")
    await wait_for(lambda: connected(admin))
    async with broker.client(token) as robot:
        ride = (
            await robot.post(
                "/api/v1/rides",
                json={"client_request_id": "a", "origin": "1", "destination": "3", "at_hall": True},
            )
        ).json()
        answer = await admin.put(
            "/api/v1/elevators/E1/mode", json={"mode": "out_of_service", "reason": "inspection"}
        )
        assert answer.status_code == 200
        assert answer.json()["mode"] == "out_of_service"
        assert not answer.json()["assignable"]
        after = (await robot.get(f"/api/v1/rides/{ride['id']}")).json()
        assert after["state"] == "failed"
        assert "E1 is out_of_service (inspection)" in after["failure_reason"]
        assert after["instruction"] == "abort"
    engine = create_engine(broker.database_url)
    async with create_sessionmaker(engine)() as session:
        rows = (await session.scalars(select(AuditRow))).all()
    await engine.dispose()
    assert [(r.action, r.target, r.detail["to"]) for r in rows if r.action == "elevator.mode"] == [
        ("elevator.mode", "E1", "out_of_service")
    ]


async def test_the_event_stream_carries_every_ride_change(broker, admin) -> None:
    token = await register(admin, "amr-1")
    await wait_for(lambda: connected(admin))
    received: list[tuple[str, dict]] = []

    async def listen() -> None:
        async with admin.stream("GET", "/api/v1/events", params={"kinds": "ride"}) as stream:
            kind = None
            async for line in stream.aiter_lines():
                if line.startswith("event: "):
                    kind = line.removeprefix("event: ")
                elif line.startswith("data: ") and kind:
                    received.append((kind, json.loads(line.removeprefix("data: "))))
                    if received[-1][1]["state"] == "car_called":
                        return

    listener = asyncio.create_task(listen())
    await wait_for(lambda: _true(broker.app.state.bus.subscribers == 1))
    async with broker.client(token) as robot:
        await robot.post(
            "/api/v1/rides",
            json={"client_request_id": "a", "origin": "2", "destination": "0", "at_hall": True},
        )
    await asyncio.wait_for(listener, 10)
    assert [data["state"] for _, data in received] == [
        "requested",
        "queued",
        "assigned",
        "car_called",
    ]
    assert {kind for kind, _ in received} == {"ride"}


async def test_heartbeat_renews_the_lease(broker, admin) -> None:
    token = await register(admin, "amr-1")
    async with broker.client(token) as robot:
        beat = await robot.post("/api/v1/robots/amr-1/heartbeat")
        assert beat.status_code == 200
        assert beat.json()["active_ride"] is None
    listed = (await admin.get("/api/v1/robots")).json()
    assert [r["id"] for r in listed] == ["amr-1"]
    assert listed[0]["lease_expires_at"] is not None


async def test_an_ended_ride_answers_409_with_its_state(broker, admin) -> None:
    token = await register(admin, "amr-1")
    async with broker.client(token) as robot:
        ride = (
            await robot.post(
                "/api/v1/rides", json={"client_request_id": "a", "origin": "2", "destination": "0"}
            )
        ).json()
        cancelled = await robot.post(
            f"/api/v1/rides/{ride['id']}/cancel", json={"reason": "mission aborted"}
        )
        assert cancelled.json()["state"] == "cancelled"
        late = await robot.post(
            f"/api/v1/rides/{ride['id']}/progress", json={"progress": "at_hall"}
        )
        assert late.status_code == 409
        assert late.json()["error"]["state"] == "cancelled"
        same = await robot.post(
            "/api/v1/rides", json={"client_request_id": "b", "origin": "2", "destination": "2"}
        )
        assert same.status_code == 422
        assert same.json()["error"]["code"] == "same_floor"
        assert (await robot.get("/api/v1/elevators/E1/queue")).status_code == 403
    assert (await admin.get("/api/v1/events", params={"kinds": "gossip"})).status_code == 422


async def test_an_unreachable_device_takes_its_car_out_and_no_robot_is_left_waiting(
    empty_database_url,
) -> None:
    emulator_context = emulated_site(SITE)
    _, site = await emulator_context.__aenter__()
    try:
        async with running_broker(empty_database_url, site) as broker:  # noqa: SIM117
            async with broker.client(await make_token(broker.database_url)) as admin:
                token = await register(admin, "amr-1")
                await wait_for(lambda: connected(admin))
                async with broker.client(token) as robot:
                    ride = (
                        await robot.post(
                            "/api/v1/rides",
                            json={
                                "client_request_id": "a",
                                "origin": "2",
                                "destination": "0",
                                "at_hall": True,
                            },
                        )
                    ).json()
                    assert ride["state"] == "car_called"
                    await emulator_context.__aexit__(None, None, None)  # the device goes away
                    emulator_context = None

                    async def told():
                        answer = (await robot.get(f"/api/v1/rides/{ride['id']}")).json()
                        return answer if answer["state"] == "failed" else None

                    failed = await wait_for(told, within_s=15)
                    assert "E1's device is unavailable" in failed["failure_reason"]
                    assert failed["instruction"] == "abort"
                    car = (await admin.get("/api/v1/elevators/E1")).json()
                    assert car["health"] == "unavailable"
                    assert not car["assignable"]
    finally:
        if emulator_context is not None:
            await emulator_context.__aexit__(None, None, None)


@pytest.mark.redis
async def test_with_redis_the_live_state_is_readable_by_other_processes(empty_database_url) -> None:
    prefix = f"test-{uuid.uuid4().hex[:8]}"
    live = LiveSettings(redis_url="redis://127.0.0.1:6379/0", redis_prefix=prefix)
    reader = RedisStore("redis://127.0.0.1:6379/0", prefix=prefix)
    try:
        async with (
            emulated_site(SITE) as (_, site),
            running_broker(empty_database_url, site, live=live) as broker,
            broker.client(await make_token(broker.database_url)) as admin,
        ):
            await wait_for(lambda: connected(admin))
            listed = (await admin.get("/api/v1/elevators")).json()
            assert [car["id"] for car in listed] == ["E1", "E2"]
            shared = await reader.car("E1")
            assert shared is not None
            assert shared["health"] == "connected"
    finally:
        await reader._redis.delete(f"{prefix}:cars")
        await reader.aclose()
