"""The one place where errors become answers: `error_of` gives the status and the error object
of every error the API knows, for REST (`install`) and for zenoh (`broker.robot_api`) alike.

Every REST error body has the same shape::

    {"error": {"code": "illegal_transition", "message": "ride ... is riding: ...",
               "state": "riding"}}

Two layers, one style each:
- the domain's errors (`broker.core.errors.DomainError`) by the table `_DOMAIN_STATUS`: 404
  unknown ids, 403 another robot's ride, 409 illegal transitions and conflicting requests (with
  the current ``state``), 422 floors and rides that cannot be;
- the API's own errors, `ApiError` and its subclasses, each carrying its status and code:
  `NotFound` (404), `Conflict` (409), `InvalidInput` (422 with ``fields``); `AuthError`: 401
  (no or bad token, with ``WWW-Authenticate: Bearer``) or 403;
- a change the database did not store (`broker.outbox.NotStored`): 503 with ``Retry-After``
  while it is kept to be stored, 500 ``not_stored`` if the database refused it for good;
- a database that is busy or unreachable (no connection within the pool's timeout, a lost
  connection): 503 ``storage_unavailable`` with ``Retry-After``, never a hang or a 500;
- a replica with no arbiter to forward to (`NoArbiter`): 503 ``no_arbiter`` with ``Retry-After``;
- request validation: 422 with ``fields``: one entry per bad field, its location and why.

Every 5xx answer is logged (with the access log off too): the first of a code at once, then
one line a second per code with how many there were, so a database outage is seen in the log
without a line per robot.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from sqlalchemy import exc as sa
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import compile_path
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from broker.auth.exceptions import AuthError
from broker.core import errors as domain
from broker.outbox import NotStored, is_transient

_DOMAIN_STATUS: list[tuple[type[domain.DomainError], int, str]] = [
    (domain.IllegalTransition, 409, "illegal_transition"),
    (domain.RequestConflict, 409, "request_conflict"),
    (domain.RobotBusy, 409, "robot_busy"),
    (domain.UnknownRide, 404, "unknown_ride"),
    (domain.UnknownElevator, 404, "unknown_elevator"),
    (domain.NotRideOwner, 403, "not_ride_owner"),
    (domain.UnknownFloor, 422, "unknown_floor"),
    (domain.NoCarServes, 422, "no_car_serves"),
    (domain.SameFloor, 422, "same_floor"),
    (domain.NoCarInService, 409, "no_car_in_service"),
]


class ApiError(Exception):
    """An error of the API layer (not of the domain): its HTTP status and code."""

    status = 400
    code = "bad_request"

    def body(self) -> dict[str, object]:
        return error_body(self.code, str(self))


class NotFound(ApiError):
    """A resource of the API that does not exist (robot, ride in the archive)."""

    status, code = 404, "not_found"

    def __init__(self, what: str, key: str) -> None:
        super().__init__(f"{what} {key!r} does not exist")


class Conflict(ApiError):
    """The resource exists already, or the request contradicts the current state (HTTP 409)."""

    status, code = 409, "conflict"


class InvalidInput(ApiError):
    """A request that is well-formed but incomplete or contradictory (HTTP 422)."""

    status, code = 422, "invalid_request"

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field

    def body(self) -> dict[str, object]:
        fields = [{"loc": ["body", self.field], "field": self.field, "message": str(self)}]
        return error_body(self.code, f"{self.field}: {self}", fields=fields)


class PayloadTooLarge(ApiError):
    """A request body (REST) or query payload (zenoh) over its limit (HTTP 413)."""

    status, code = 413, "payload_too_large"

    def __init__(self, limit: int) -> None:
        super().__init__(f"the body is over {limit} bytes")


class UnknownKey(ApiError):
    """A zenoh query on a key the robot API does not have (the REST API's unknown path)."""

    status, code = 404, "unknown_key"

    def __init__(self, key: str) -> None:
        super().__init__(f"no robot API query at {key!r} (docs/robot-api.md lists them)")


class NoArbiter(ApiError):
    """A replica that does not drive the cars and cannot reach the one that does (HTTP 503,
    ``Retry-After``): the request is not taken; re-send it (docs/design.md, Replicas)."""

    status, code = 503, "no_arbiter"


def error_body(code: str, message: str, **extra: object) -> dict[str, object]:
    return {"error": {"code": code, "message": message, **extra}}


class FieldError(BaseModel):
    loc: list[str]
    field: str
    message: str


class ErrorDetail(BaseModel):
    code: str = Field(description="stable, machine-readable: branch on it")
    message: str = Field(description="for people; wording may change")
    state: str | None = Field(default=None, description="with illegal_transition only")
    fields: list[FieldError] | None = Field(default=None, description="with invalid_request")


class ErrorOut(BaseModel):
    """Every error answer of the API."""

    error: ErrorDetail


def _error(description: str) -> dict[str, Any]:
    return {"model": ErrorOut, "description": description}


# the answers every route of the API may give besides its own success (the OpenAPI document
# lists them, so that a generated client knows them)
ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    401: _error("no, malformed, unknown or revoked token"),
    403: _error("the token's role or robot may not do this"),
    404: _error("an unknown ride, robot or elevator"),
    409: _error("the request contradicts the current state"),
    413: _error("the body is over 64 KiB"),
    422: _error("a body, path or query value that does not validate"),
    503: _error("the database is busy or unreachable (Retry-After)"),
}
MAX_BODY_BYTES = 64 * 1024


class BodyLimit:
    """ASGI middleware: a request body over `MAX_BODY_BYTES` is answered 413, read no further
    (by its Content-Length, or as it arrives when it has none)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = dict(scope["headers"]).get(b"content-length")
        if length is not None:
            if not length.isdigit() or int(length) > MAX_BODY_BYTES:
                await _too_large(send)
                return
            await self.app(scope, receive, send)  # the server reads no more than it says
            return
        if scope["method"] in ("GET", "HEAD", "OPTIONS", "DELETE"):
            # no body expected: the original receive (the event stream reaches its transport)
            await self.app(scope, receive, send)
            return
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            message = await receive()
            seen += len(message.get("body", b""))
            if seen > MAX_BODY_BYTES:
                raise _BodyTooLarge
            return message

        try:
            await self.app(scope, limited, send)
        except _BodyTooLarge:
            await _too_large(send)


class _BodyTooLarge(Exception):
    pass


async def _too_large(send: Send) -> None:
    response = JSONResponse(PayloadTooLarge(MAX_BODY_BYTES).body(), 413)
    await send({"type": "http.response.start", "status": 413, "headers": response.raw_headers})
    await send({"type": "http.response.body", "body": response.body})


def _allowed_methods(request: Request) -> list[str]:
    """Every method the API has for this path (for 405's ``Allow``), from its own OpenAPI
    document: the one list of what each path takes."""
    methods: set[str] = set()
    for template, operations in request.app.openapi()["paths"].items():
        pattern, _, _ = compile_path(template)
        if pattern.match(request.url.path):
            methods.update(method.upper() for method in operations)
    return sorted(methods)


def error_of(exc: BaseException) -> tuple[int, dict[str, object]] | None:
    """The status and the error object (``{"code", "message", ...}``) of an error the API
    answers clearly, whichever transport asked (REST here, zenoh in `broker.robot_api`); None
    for anything else (a bug: 500)."""
    if isinstance(exc, AuthError):
        code = "unauthorized" if exc.status_code == 401 else "forbidden"
        return exc.status_code, {"code": code, "message": exc.message}
    if isinstance(exc, ApiError):
        return exc.status, _inner(exc.body())
    if isinstance(exc, NotStored):
        if exc.transient:
            return 503, {"code": "storage_unavailable", "message": str(exc)}
        return 500, {"code": "not_stored", "message": str(exc)}
    if isinstance(exc, sa.DBAPIError | sa.TimeoutError):
        if not is_transient(exc):
            return None
        message = f"the database is busy or unreachable ({type(exc).__name__}); try again"
        return 503, {"code": "storage_unavailable", "message": message}
    if isinstance(exc, domain.DomainError):
        for kind, status, code in _DOMAIN_STATUS:
            if isinstance(exc, kind):
                extra = {"state": exc.state} if isinstance(exc, domain.IllegalTransition) else {}
                return status, {"code": code, "message": str(exc), **extra}
        return 400, {"code": "domain_error", "message": str(exc)}
    return None


def invalid_request(errors: Sequence[Mapping[str, Any]]) -> dict[str, object]:
    """The 422 error object of validation errors (pydantic's, each with ``loc`` starting with
    where the value was: ``body``, ``path``, ``query``): one entry per bad field."""
    fields = [
        {
            "loc": [str(p) for p in err["loc"]],
            "field": ".".join(str(p) for p in err["loc"][1:]) or str(err["loc"][0]),
            "message": err["msg"],
        }
        for err in errors
    ]
    summary = "; ".join(f"{f['field']}: {f['message']}" for f in fields)
    return {"code": "invalid_request", "message": summary, "fields": fields}


def _inner(body: dict[str, object]) -> dict[str, object]:
    inner = body["error"]
    assert isinstance(inner, dict)
    return inner


class _Throttled:
    """The log of 5xx answers: at most one line a second per error code."""

    def __init__(
        self,
        logger: logging.Logger,
        period_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._logger, self._period_s, self._clock = logger, period_s, clock
        self._since: dict[str, tuple[float, int]] = {}  # code -> (last line at, answers since)

    def note(self, code: str, what: str) -> None:
        now = self._clock()
        last, count = self._since.get(code, (float("-inf"), 0))
        if now - last < self._period_s:
            self._since[code] = (last, count + 1)
            return
        self._since[code] = (now, 0)
        more = f" (and {count} more since the last line)" if count else ""
        self._logger.warning("answered %s to %s%s", code, what, more)


_server_errors = _Throttled(logging.getLogger("broker.api"))


def install(app: FastAPI) -> None:
    app.add_middleware(BodyLimit)

    @app.exception_handler(AuthError)
    @app.exception_handler(ApiError)
    @app.exception_handler(NotStored)
    @app.exception_handler(sa.DBAPIError)
    @app.exception_handler(sa.TimeoutError)
    @app.exception_handler(domain.DomainError)
    async def _known(request: Request, exc: Exception) -> JSONResponse:
        found = error_of(exc)
        if found is None:
            raise exc
        status, error = found
        if status >= 500:
            _server_errors.note(str(error["code"]), f"{request.method} {request.url.path}")
        headers = None
        if status == 401:
            headers = {"WWW-Authenticate": "Bearer"}
        elif error["code"] in ("storage_unavailable", "no_arbiter"):
            headers = {"Retry-After": "1"}
        return JSONResponse({"error": error}, status, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse({"error": invalid_request(exc.errors())}, 422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        if exc.status_code == 400 and "parsing the body" in str(exc.detail):
            # a body that is not JSON at all (invalid UTF-8, nested past the parser's depth)
            fields = [{"loc": ["body"], "field": "body", "message": "not valid JSON"}]
            body = error_body("invalid_request", "body: not valid JSON", fields=fields)
            return JSONResponse(body, 422)
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            headers["Allow"] = ", ".join(_allowed_methods(request))
        return JSONResponse(
            error_body("http_error", str(exc.detail)), exc.status_code, headers=headers
        )
