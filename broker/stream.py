"""/api/v1/events: every state change as server-sent events (framing in docs/api.md).

Each event is ``id: N``, ``event: ride|elevator``, ``data: <the ride or elevator as in the REST
API>``. Robots see only their own rides, replayed events included.

- Position: the first block (``: connected``) and every keepalive carry ``id:`` (the last
  event this reader has been given or passed over), so a reconnect resumes where it was.
- Replay: with ``Last-Event-ID`` (or ``?last_event_id=``) the reader first gets the kept
  events after that id; if they are not all kept, a ``lagged`` event instead.
- Keepalive: a ``: keepalive`` comment once nothing was written to this reader for
  `EventSettings.keepalive_s`, however many events it does not see go by.
- Shutdown: the stream ends when the server shuts down (`broker.app.Server` closes the bus),
  so that a reader never holds a stopping broker up; it reconnects to the next one.
- Lagged: a gap in the ids the reader is given (its queue overflowed) is announced by a
  ``lagged`` event before the first event after the gap. So that a reader that stops reading
  fills its queue rather than the kernel's buffers (which grow to megabytes), the stream's
  socket send buffer and transport buffer are kept small (`limit_buffering`).
"""

from __future__ import annotations

import asyncio
import json
import logging
import socket
from collections.abc import AsyncIterator
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, Header, Query, Request
from fastapi.responses import StreamingResponse

from broker.auth.dependencies import require_robot_or_operator
from broker.auth.service import Principal
from broker.config import Settings
from broker.elevators.schemas import ElevatorOut
from broker.errors import ERROR_RESPONSES
from broker.events import BusClosed, Event, EventBus, Missed, Rendered
from broker.rides.schemas import RideOut
from broker.state import get_readers_bus

router = APIRouter(tags=["events"], responses=ERROR_RESPONSES)
KINDS = ("ride", "elevator", "alert")
SEND_BUFFER = 32 * 1024  # bytes the socket (the kernel doubles it) and the transport may hold

log = logging.getLogger(__name__)


def render(kind: str, data: Any) -> str:
    """An event's data as the REST API shows the ride, the elevator or the alert (the
    buses' `render`)."""
    if isinstance(data, Rendered):
        return data.json
    if kind == "alert":  # already its view (`AlertOut`)
        return str(data.model_dump_json())
    view = RideOut.of(data) if kind == "ride" else ElevatorOut.of(data)
    return view.model_dump_json()


def view_json(event: Event) -> str:
    """The event's data as the REST API shows it: rendered once by its bus, or now."""
    return event.json if event.json is not None else render(event.kind, event.data)


def format_event(event: Event) -> str:
    """The event as SSE."""
    return f"id: {event.id}\nevent: {event.kind}\ndata: {view_json(event)}\n\n"


def format_lagged(position: int, dropped: int | None, reason: str | None = None) -> str:
    data: dict[str, object] = {"dropped": dropped}
    if reason is not None:
        data["replay"] = reason
    return f"id: {position}\nevent: lagged\ndata: {json.dumps(data)}\n\n"


def limit_buffering(request: Request, size: int = SEND_BUFFER) -> bool:
    """Keep what this connection may hold in the server's buffers small (`size` bytes in the
    asyncio transport, a fixed socket send buffer instead of Linux's autotuned one, up to
    4 MiB). Reaches the transport through the server's `receive` (uvicorn's request cycle);
    with a server that does not expose it, does nothing and returns False."""
    transport = getattr(getattr(request.receive, "__self__", None), "transport", None)
    if not isinstance(transport, asyncio.WriteTransport):
        return False
    transport.set_write_buffer_limits(high=size)
    sock = transport.get_extra_info("socket")
    if sock is not None and sock.family in (socket.AF_INET, socket.AF_INET6):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, size)
    return True


def _parse_id(value: str) -> int:
    """An id as this broker writes them; anything else is an id no process of ours wrote."""
    return int(value) if value.isascii() and value.isdigit() else -1


async def _keepalive_s(request: Request) -> float:
    settings: Settings = request.app.state.settings
    return settings.events.keepalive_s


@router.get(
    "/events",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {}}}},
)
async def events(
    request: Request,
    bus: Annotated[EventBus, Depends(get_readers_bus)],
    principal: Annotated[Principal, Depends(require_robot_or_operator("viewer"))],
    keepalive_s: Annotated[float, Depends(_keepalive_s)],
    kinds: Annotated[list[Literal["ride", "elevator", "alert"]] | None, Query()] = None,
    last_event_id: Annotated[str | None, Query(max_length=64)] = None,
    last_event_id_header: Annotated[
        str | None, Header(alias="Last-Event-ID", max_length=64)
    ] = None,
) -> StreamingResponse:
    wanted = set(kinds or KINDS)
    resume = last_event_id_header or last_event_id  # EventSource sends the header on reconnect
    if not limit_buffering(request):
        log.debug("event stream: the server's buffers could not be limited")

    def visible(event: Event) -> bool:
        if event.kind not in wanted:
            return False
        return not principal.is_robot or (
            event.kind == "ride" and event.data.robot_id == principal.subject
        )

    async def stream() -> AsyncIterator[str]:
        loop = asyncio.get_running_loop()
        last_id = None if resume is None else _parse_id(resume)
        async with bus.subscribe(last_id=last_id) as subscription:
            missed: Missed | None = subscription.missed
            position = subscription.position
            if missed is not None:
                yield ": connected\n\n"
                yield format_lagged(position, missed.dropped, missed.reason)
            else:
                yield f": connected\nid: {last_id if last_id is not None else position}\n\n"
            for event in subscription.replay:
                if visible(event):
                    yield format_event(event)
            deadline = loop.time() + keepalive_s
            while True:
                try:
                    async with asyncio.timeout_at(deadline):
                        event = await subscription.next()
                except TimeoutError:
                    yield f": keepalive\nid: {position}\n\n"
                    deadline = loop.time() + keepalive_s
                    continue
                except BusClosed:  # the server shuts down: the reader reconnects
                    return
                if position and event.id > position + 1:  # 0: before a replica's 1st event
                    yield format_lagged(event.id - 1, event.id - position - 1)
                    deadline = loop.time() + keepalive_s
                position = event.id
                if visible(event):
                    yield format_event(event)
                    deadline = loop.time() + keepalive_s

    return StreamingResponse(
        stream(),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )
