"""/api/v1/events: every state change as server-sent events.

Each event is ``id: N``, ``event: ride|elevator``, ``data: <the ride or elevator as in the REST
API>``. A comment line is sent every `KEEPALIVE_S` so proxies keep the stream open, and a
``lagged`` event says how many events a slow client missed. Robots see only their own rides.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import StreamingResponse

from broker.auth.dependencies import require_robot_or_operator
from broker.auth.service import Principal
from broker.elevators.schemas import ElevatorOut
from broker.events import Event, EventBus
from broker.rides.schemas import RideOut
from broker.state import get_bus

router = APIRouter(tags=["events"])
KEEPALIVE_S = 15.0
KINDS = ("ride", "elevator")


def format_event(event: Event) -> str:
    """The event as SSE, its data as the REST API shows the ride or the elevator."""
    view = RideOut.of(event.data) if event.kind == "ride" else ElevatorOut.of(event.data)
    return f"id: {event.id}\nevent: {event.kind}\ndata: {view.model_dump_json()}\n\n"


@router.get(
    "/events",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {}}}},
)
async def events(
    request: Request,
    bus: Annotated[EventBus, Depends(get_bus)],
    principal: Annotated[Principal, Depends(require_robot_or_operator("viewer"))],
    kinds: Annotated[list[Literal["ride", "elevator"]] | None, Query()] = None,
) -> StreamingResponse:
    wanted = set(kinds or KINDS)

    def visible(event: Event) -> bool:
        if event.kind not in wanted:
            return False
        return not principal.is_robot or (
            event.kind == "ride" and event.data.robot_id == principal.subject
        )

    async def stream() -> AsyncIterator[str]:
        async with bus.subscribe() as subscription:
            yield ": connected\n\n"
            reported = 0
            while not await request.is_disconnected():
                try:
                    async with asyncio.timeout(KEEPALIVE_S):
                        event = await subscription.next()
                except TimeoutError:
                    yield ": keepalive\n\n"
                    continue
                if subscription.dropped > reported:
                    missed = json.dumps({"dropped": subscription.dropped - reported})
                    yield f"event: lagged\ndata: {missed}\n\n"
                    reported = subscription.dropped
                if visible(event):
                    yield format_event(event)

    return StreamingResponse(
        stream(),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )
