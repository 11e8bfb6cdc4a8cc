"""`RobotApi.answer`: one query of the robot API (a key, a payload, a token) to its reply.

Checks in the REST API's order (docs/api.md), each failure an error reply that changes
nothing: the payload's size (``payload_too_large``), the key (``unknown_key``), the token
(``unauthorized``), the role (``forbidden``), the id in the key and the body
(``invalid_request``, pydantic's detail), then the ride action or the heartbeat that REST
calls too (`broker.rides.actions`, `broker.robots.service.heartbeat`). Errors are those of
`broker.errors.error_of`: the REST code and status.
"""

from __future__ import annotations

import json
import logging
from typing import Annotated, Any

from pydantic import BaseModel, Field, TypeAdapter, ValidationError
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from broker.api_types import ID_PATTERN, ROBOT_PATTERN
from broker.auth.authenticator import Authenticator
from broker.auth.exceptions import InvalidToken
from broker.auth.service import OperatorRole, Principal, admit_robot_or_operator
from broker.engine import Engine
from broker.errors import PayloadTooLarge, UnknownKey, error_of, invalid_request
from broker.events import EventBus
from broker.rides import actions
from broker.rides.schemas import CancelIn, ObservationIn, ProgressIn, RideCreate, RideOut
from broker.rides.service import to_datetime
from broker.robot_api.schemas import Empty, RideReply, RideRequested
from broker.robots.schemas import AlertIn, HeartbeatOut
from broker.robots.service import heartbeat, raise_alert
from site_model.keys import ApiKey, Route, parse_api_key

__all__ = ["Answer", "RobotApi"]

log = logging.getLogger(__name__)

Answer = tuple[bool, bytes]  # (success, the reply's JSON)

# who may call each route (as the REST route's dependency says) and the body it takes
ROLES: dict[Route, OperatorRole] = {
    "request": "operator",
    "ride": "viewer",
    "progress": "viewer",
    "observations": "viewer",
    "cancel": "viewer",
    "heartbeat": "admin",
    "alert": "admin",
}
BODIES: dict[Route, type[BaseModel]] = {
    "request": RideCreate,
    "ride": Empty,
    "progress": ProgressIn,
    "observations": ObservationIn,
    "cancel": CancelIn,
    "heartbeat": Empty,
    "alert": AlertIn,
}
_RIDE_ID = TypeAdapter(Annotated[str, Field(pattern=ID_PATTERN)])
_ROBOT_ID = TypeAdapter(Annotated[str, Field(pattern=ROBOT_PATTERN)])


class RobotApi:
    def __init__(
        self,
        *,
        site_name: str,
        engine: Engine,
        bus: EventBus,
        authenticator: Authenticator,
        readers: async_sessionmaker[AsyncSession],
        writer: async_sessionmaker[AsyncSession],
        max_payload_bytes: int,
    ) -> None:
        self.site_name = site_name
        self._engine, self._bus, self._authenticator = engine, bus, authenticator
        self._readers, self._writer = readers, writer
        self._max_payload = max_payload_bytes

    async def answer(self, key: str, payload: bytes, attachment: bytes | None) -> Answer:
        """The reply to one query; never raises (an unexpected error is ``internal_error``)."""
        try:
            return True, await self._answer(key, payload, attachment)
        except _Invalid as exc:
            status, error = 422, invalid_request(exc.errors)
        except Exception as exc:
            found = error_of(exc)
            if found is None:
                log.exception("robot API: %s failed", key)
                found = 500, {"code": "internal_error", "message": type(exc).__name__}
            status, error = found
        reply = {"code": error["code"], "status": status, "message": error["message"]}
        reply.update((k, v) for k, v in error.items() if k not in reply)  # state, fields
        return False, json.dumps(reply).encode()

    async def _answer(self, key: str, payload: bytes, attachment: bytes | None) -> bytes:
        if len(payload) > self._max_payload:
            raise PayloadTooLarge(self._max_payload)
        route = parse_api_key(self.site_name, key)
        if route is None:
            raise UnknownKey(key)
        principal = await self._principal(attachment)
        admit_robot_or_operator(principal, ROLES[route.route])
        key_id = _key_id(route)
        body = _body(BODIES[route.route], payload)
        return await self._act(route, key_id, body, principal)

    async def _principal(self, attachment: bytes | None) -> Principal:
        if attachment is None:
            raise InvalidToken("missing token: the query's attachment carries it")
        try:
            token = attachment.decode("utf-8")
        except UnicodeDecodeError:
            raise InvalidToken("invalid token: not UTF-8") from None
        return await self._authenticator.principal(token)

    async def _act(self, route: ApiKey, key_id: str, body: Any, principal: Principal) -> bytes:
        engine = self._engine
        match route.route:
            case "request":
                ride, created = await actions.request(engine, self._readers, principal, body)
                return _json(RideRequested(created=created, ride=RideOut.of(ride)))
            case "ride":
                ride = await actions.read(engine, principal, key_id)
                return _json(RideReply(ride=RideOut.of(ride, history=True)))
            case "progress":
                ride = await actions.progress(engine, principal, key_id, body)
            case "observations":
                ride = await actions.observe(engine, principal, key_id, body)
            case "cancel":
                ride = await actions.cancel(engine, self._writer, principal, key_id, body)
            case "alert":
                async with self._writer() as session:
                    alert = await raise_alert(self._bus, session, principal, key_id, body)
                return _json(alert)
            case "heartbeat":
                lease, active = await heartbeat(engine, self._readers, principal, key_id)
                beat = HeartbeatOut(
                    robot_id=key_id,
                    lease_expires_at=to_datetime(lease),
                    active_ride=RideOut.of(active) if active else None,
                )
                return _json(beat)
        return _json(RideReply(ride=RideOut.of(ride)))


def _key_id(route: ApiKey) -> str:
    """The ride's or the robot's id in the key, validated as REST validates its path."""
    if route.id is None:
        return ""
    by_robot = route.route in ("heartbeat", "alert")
    adapter, name = (_ROBOT_ID, "robot_id") if by_robot else (_RIDE_ID, "ride_id")
    try:
        return adapter.validate_python(route.id)
    except ValidationError as exc:
        raise _located(exc, "key", name) from None


def _body(model: type[BaseModel], payload: bytes) -> BaseModel:
    if model is Empty and not payload:
        payload = b"{}"
    try:
        return model.model_validate_json(payload)
    except ValidationError as exc:
        raise _located(exc, "body") from None


class _Invalid(Exception):
    """Validation errors located where the value was (``body``, ``key``), as REST's start
    with ``body``, ``path``, ``query``."""

    def __init__(self, errors: list[dict[str, Any]]) -> None:
        super().__init__(errors)
        self.errors = errors


def _located(exc: ValidationError, *where: str) -> _Invalid:
    return _Invalid([{**e, "loc": (*where, *e["loc"])} for e in exc.errors()])


def _json(model: BaseModel) -> bytes:
    return model.model_dump_json().encode()
