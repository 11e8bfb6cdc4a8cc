"""The one place where errors become HTTP answers.

Every error body has the same shape::

    {"error": {"code": "illegal_transition", "message": "ride ... is riding: ...",
               "state": "riding"}}

- `AuthError`: 401 (no or bad token, with ``WWW-Authenticate: Bearer``) or 403.
- `DomainError`: 404 unknown ids, 403 another robot's ride, 409 illegal transitions and
  conflicting requests (with the current ``state``), 422 floors and rides that cannot be.
- request validation: 422 with ``fields``: one entry per bad field, its location and why.
"""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from broker.auth.exceptions import AuthError
from broker.core import errors as domain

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


class NotFound(domain.DomainError):
    """A resource of the API that does not exist (robot, ride in the archive)."""

    def __init__(self, what: str, key: str) -> None:
        super().__init__(f"{what} {key!r} does not exist")


class Conflict(domain.DomainError):
    """The resource exists already, or the request contradicts the current state (HTTP 409)."""


class InvalidInput(domain.DomainError):
    """A request that is well-formed but incomplete or contradictory (HTTP 422)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


def error_body(code: str, message: str, **extra: object) -> dict[str, object]:
    return {"error": {"code": code, "message": message, **extra}}


def install(app: FastAPI) -> None:
    @app.exception_handler(AuthError)
    async def _auth(_: Request, exc: AuthError) -> JSONResponse:
        code = "unauthorized" if exc.status_code == 401 else "forbidden"
        headers = {"WWW-Authenticate": "Bearer"} if exc.status_code == 401 else None
        return JSONResponse(error_body(code, exc.message), exc.status_code, headers=headers)

    @app.exception_handler(domain.DomainError)
    async def _domain(_: Request, exc: domain.DomainError) -> JSONResponse:
        if isinstance(exc, Conflict):
            return JSONResponse(error_body("conflict", str(exc)), 409)
        if isinstance(exc, NotFound):
            return JSONResponse(error_body("not_found", str(exc)), 404)
        if isinstance(exc, InvalidInput):
            fields = [{"loc": ["body", exc.field], "field": exc.field, "message": str(exc)}]
            summary = f"{exc.field}: {exc}"
            return JSONResponse(error_body("invalid_request", summary, fields=fields), 422)
        for kind, status, code in _DOMAIN_STATUS:
            if isinstance(exc, kind):
                extra = {"state": exc.state} if isinstance(exc, domain.IllegalTransition) else {}
                return JSONResponse(error_body(code, str(exc), **extra), status)
        return JSONResponse(error_body("domain_error", str(exc)), 400)

    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        fields = [
            {
                "loc": [str(p) for p in err["loc"]],
                "field": ".".join(str(p) for p in err["loc"][1:]) or str(err["loc"][0]),
                "message": err["msg"],
            }
            for err in exc.errors()
        ]
        summary = "; ".join(f"{f['field']}: {f['message']}" for f in fields)
        return JSONResponse(error_body("invalid_request", summary, fields=fields), 422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        return JSONResponse(
            error_body("http_error", str(exc.detail)), exc.status_code, headers=exc.headers
        )
