"""A standby replica forwards the REST API to the arbiter (docs/design.md, Replicas).

`Forward` is an ASGI middleware: a request under ``/api/v1/`` that reaches a replica which is
not the arbiter is sent on to the arbiter's advertised URL, method, path, query, headers
(``Authorization`` included) and body as they came, and the arbiter's answer is given back as
it is. The event stream and the replica's status are answered locally. No arbiter known, the
arbiter unreachable, or a request already forwarded once (the lease moved meanwhile): ``503``
``no_arbiter`` with ``Retry-After``, and nothing was done: re-send it (requests are idempotent).
"""

from __future__ import annotations

from collections.abc import Callable

import httpx
from fastapi.responses import JSONResponse, Response
from starlette.requests import Request
from starlette.types import ASGIApp, Receive, Scope, Send

from broker.errors import error_body
from broker.replicas.replica import Replica

__all__ = ["FORWARDED", "LOCAL_PATHS", "Forward"]

FORWARDED = "x-broker-forwarded-by"  # the replica that forwarded the request
LOCAL_PATHS = frozenset({"/api/v1/events", "/api/v1/replica"})
# hop-by-hop, or recomputed by whoever sends the message on
_DROPPED = frozenset(
    {"host", "content-length", "transfer-encoding", "connection", "keep-alive", "content-encoding"}
)


class Forward:
    def __init__(
        self,
        app: ASGIApp,
        *,
        replica: Callable[[], Replica | None],
        client: Callable[[], httpx.AsyncClient],
    ) -> None:
        self.app, self._replica, self._client = app, replica, client

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        replica = self._replica() if scope["type"] == "http" else None
        path: str = scope.get("path", "")
        if (
            replica is None
            or replica.is_arbiter
            or not path.startswith("/api/v1/")
            or path in LOCAL_PATHS
        ):
            await self.app(scope, receive, send)
            return
        response = await self._forward(replica, Request(scope, receive))
        await response(scope, receive, send)

    async def _forward(self, replica: Replica, request: Request) -> Response:
        url = replica.arbiter_url
        if request.headers.get(FORWARDED):
            return _no_arbiter(f"forwarded by {request.headers[FORWARDED]} to a standby")
        if url is None:
            return _no_arbiter(f"replica {replica.id} knows no arbiter")
        headers = [(k, v) for k, v in request.headers.items() if k.lower() not in _DROPPED]
        headers.append((FORWARDED, replica.id))
        target = url.rstrip("/") + request.url.path
        if request.url.query:
            target += "?" + request.url.query
        try:
            answer = await self._client().request(
                request.method, target, headers=headers, content=await request.body()
            )
        except httpx.HTTPError as exc:
            return _no_arbiter(f"the arbiter at {url} did not answer ({type(exc).__name__})")
        kept = [(k, v) for k, v in answer.headers.multi_items() if k.lower() not in _DROPPED]
        response = Response(answer.content, answer.status_code)
        for key, value in kept:
            response.headers.append(key, value)
        return response


def _no_arbiter(why: str) -> JSONResponse:
    body = error_body("no_arbiter", f"no arbiter to take the request: {why}; try again")
    return JSONResponse(body, 503, headers={"Retry-After": "1"})
