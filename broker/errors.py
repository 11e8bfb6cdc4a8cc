"""The one place where errors become HTTP answers.

Every error body has the same shape::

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
- request validation: 422 with ``fields``: one entry per bad field, its location and why.
"""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy import exc as sa
from starlette.exceptions import HTTPException as StarletteHTTPException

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


def error_body(code: str, message: str, **extra: object) -> dict[str, object]:
    return {"error": {"code": code, "message": message, **extra}}


def install(app: FastAPI) -> None:
    @app.exception_handler(AuthError)
    async def _auth(_: Request, exc: AuthError) -> JSONResponse:
        code = "unauthorized" if exc.status_code == 401 else "forbidden"
        headers = {"WWW-Authenticate": "Bearer"} if exc.status_code == 401 else None
        return JSONResponse(error_body(code, exc.message), exc.status_code, headers=headers)

    @app.exception_handler(ApiError)
    async def _api(_: Request, exc: ApiError) -> JSONResponse:
        return JSONResponse(exc.body(), exc.status)

    @app.exception_handler(NotStored)
    async def _not_stored(_: Request, exc: NotStored) -> JSONResponse:
        if exc.transient:
            body = error_body("storage_unavailable", str(exc))
            return JSONResponse(body, 503, headers={"Retry-After": "1"})
        return JSONResponse(error_body("not_stored", str(exc)), 500)

    @app.exception_handler(sa.DBAPIError)
    @app.exception_handler(sa.TimeoutError)
    async def _database(_: Request, exc: Exception) -> JSONResponse:
        if not is_transient(exc):
            raise exc
        message = f"the database is busy or unreachable ({type(exc).__name__}); try again"
        body = error_body("storage_unavailable", message)
        return JSONResponse(body, 503, headers={"Retry-After": "1"})

    @app.exception_handler(domain.DomainError)
    async def _domain(_: Request, exc: domain.DomainError) -> JSONResponse:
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
