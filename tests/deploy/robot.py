"""A robot riding through the native topology as the robot agent does (robot_agent.procedure),
seeing the door through the emulated car's truth, over zenoh (`BrokerLink`) or REST
(`RestLink`, the same calls); every call re-sent while no broker answers (a takeover)."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

import httpx

from robot_agent import procedure as proc
from robot_agent.link import BrokerUnreachable, Truth

DRIVE_S = 2.0  # seconds the robot takes to drive in or out
OPEN = 0.3  # door fraction from which the robot's detector says "open"
T = TypeVar("T")


class RideLike(Protocol):
    id: str
    state: str
    instruction: str


class Link(Protocol):
    async def request_ride(
        self, client_request_id: str, origin: str, destination: str, *, at_hall: bool
    ) -> tuple[Any, bool]: ...
    async def ride(self, ride_id: str) -> Any: ...
    async def progress(self, ride_id: str, progress: str) -> Any: ...
    async def observe(self, ride_id: str, kind: str, value: float | None = None) -> Any: ...
    async def heartbeat(self) -> Any: ...


@dataclass
class RestRide:
    id: str
    state: str
    instruction: str


class RestLink:
    """The robot's calls over the REST API of one replica (docs/api.md)."""

    def __init__(self, http: httpx.AsyncClient, robot_id: str) -> None:
        self.http, self.robot_id = http, robot_id

    async def _call(self, method: str, path: str, body: dict | None = None) -> dict:
        try:
            answer = await self.http.request(method, path, json=body)
        except httpx.TransportError as exc:
            raise BrokerUnreachable(f"{path}: {exc!r}") from None
        if answer.status_code == 503:  # no arbiter (a takeover): nothing was done
            raise BrokerUnreachable(f"{path}: {answer.text}")
        assert answer.status_code < 300, f"{method} {path}: {answer.status_code} {answer.text}"
        result: dict = answer.json()
        return result

    @staticmethod
    def _ride(body: dict) -> RestRide:
        return RestRide(body["id"], body["state"], body["instruction"])

    async def request_ride(
        self, client_request_id: str, origin: str, destination: str, *, at_hall: bool
    ) -> tuple[RestRide, bool]:
        body = {"client_request_id": client_request_id, "origin": origin,
                "destination": destination, "at_hall": at_hall}  # fmt: skip
        return self._ride(await self._call("POST", "/api/v1/rides", body)), True

    async def ride(self, ride_id: str) -> RestRide:
        return self._ride(await self._call("GET", f"/api/v1/rides/{ride_id}"))

    async def progress(self, ride_id: str, progress: str) -> RestRide:
        body = {"progress": str(progress)}
        return self._ride(await self._call("POST", f"/api/v1/rides/{ride_id}/progress", body))

    async def observe(self, ride_id: str, kind: str, value: float | None = None) -> RestRide:
        body = {"observation": str(kind), "value": value}
        return self._ride(await self._call("POST", f"/api/v1/rides/{ride_id}/observations", body))

    async def heartbeat(self) -> dict:
        return await self._call("POST", f"/api/v1/robots/{self.robot_id}/heartbeat")


async def again(call: Callable[[], Awaitable[T]], *, within_s: float = 60.0) -> T:
    """`call()`, re-sent while no broker answers (requests are idempotent: docs/api.md)."""
    deadline = time.monotonic() + within_s
    while True:
        try:
            return await call()
        except BrokerUnreachable:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)


async def ride(
    link: Link,
    truth: dict[str, Truth],
    *,
    origin: str,
    destination: str,
    on_state: Callable[[str], Awaitable[None]] | None = None,
) -> tuple[str, str]:
    """One ride on E1: its id and the state it ended in. `on_state` is told every state the
    robot sees (the test kills a replica there); the robot leaves the car at `destination`."""
    ride, _ = await again(
        lambda: link.request_ride(
            f"topology-{origin}-{destination}", origin, destination, at_hall=True
        )
    )
    procedure, _ = proc.RideProcedure.start(at_hall=True)
    floor, driving_until, beat = origin, None, time.monotonic()
    while procedure.phase is not proc.Phase.over:
        await asyncio.sleep(0.1)
        if time.monotonic() - beat > 2.0:
            beat = time.monotonic()
            await again(link.heartbeat)
        ride = await again(lambda r=ride.id: link.ride(r))
        if on_state is not None:
            await on_state(ride.state)
        car = truth.get("E1")
        in_car = procedure.phase in (proc.Phase.entering, proc.Phase.inside)
        door_open = car is not None and car.door_fraction > OPEN and (in_car or car.floor == floor)
        arrived = driving_until is not None and time.monotonic() >= driving_until
        if arrived:
            driving_until = None
        view = proc.RideView(proc.Instruction(ride.instruction), ride.state)
        procedure, output = procedure.step(view, proc.Seen(door_open=door_open, arrived=arrived))
        if output.actions and isinstance(output.actions[0], proc.DriveTo):
            driving_until = time.monotonic() + DRIVE_S
        for report in output.reports:
            if isinstance(report, proc.ProgressReport):
                if report.progress is proc.Progress.exited:
                    floor = car.floor if car is not None and car.floor else "between floors"
                ride = await again(lambda i=ride.id, r=report: link.progress(i, r.progress))
            else:
                ride = await again(
                    lambda i=ride.id, r=report: link.observe(i, r.observation, r.value)
                )
    assert floor == destination, f"the robot left the car at {floor}, not {destination}"
    final = await again(lambda: link.ride(ride.id))
    return final.id, final.state
