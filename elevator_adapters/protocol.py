"""The button device's wire protocol, version 1: pure encoding and decoding, no I/O.

Specified in ``docs/device-protocol.md``; this module is its executable half, shared by the
client adapters and the emulated device. In short: lines of printable ASCII ended by LF (at
most `MAX_LINE_BYTES` with the LF); the device greets with ``HELLO key=value...``; requests are
``<id> <VERB> [arg]``; replies ``<id> ACK [key=value...]``, ``<id> PONG`` or
``<id> ERR <CODE> <text>``; unsolicited ``EVENT key=value...``; id ``*`` marks an error about
the connection itself, after which the device closes it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from enum import StrEnum

__all__ = [
    "FATAL_CODES",
    "MAX_LINE_BYTES",
    "PROTOCOL_VERSION",
    "SUPPORTED_VERSIONS",
    "ErrorCode",
    "Event",
    "Hello",
    "LineError",
    "Reply",
    "Request",
    "Verb",
    "decode_line",
    "encode_line",
    "format_error",
    "format_fields",
    "format_line",
    "format_message",
    "parse_device_line",
    "parse_request",
]

PROTOCOL_VERSION = 1
SUPPORTED_VERSIONS: tuple[int, ...] = (1,)
MAX_LINE_BYTES = 512  # including the terminating LF

_ID = re.compile(r"^[0-9]{1,9}$")
_TOKEN = re.compile(r"^[A-Za-z0-9_.+,\-]+$")
_FLOOR = re.compile(r"^[A-Za-z0-9_.+\-]{1,64}$")  # a floor name, as in the site file
_CLIENT = re.compile(r"^client=[\x21-\x7e]{1,64}$")  # HELLO's only optional field
_PRINTABLE = re.compile(r"^[\x20-\x7e]*$")


class Verb(StrEnum):
    HELLO = "HELLO"  # HELLO <version> [client=<name>]
    FLOOR = "FLOOR"  # FLOOR <floor>: press its car button (paper: send_elevator(ID, FLOOR))
    KEEPOPEN = "KEEPOPEN"  # hold the door-open button (paper: KeepOpen); renews the hold
    CLOSE = "CLOSE"  # release the door-open button (paper: Close)
    ALARM = "ALARM"  # press the alarm button (paper: Alarm)
    PING = "PING"  # keepalive; answered PONG
    STATUS = "STATUS"  # the device's state, in the ACK's fields


_ARITY: dict[Verb, tuple[int, int]] = {
    Verb.HELLO: (1, 2),
    Verb.FLOOR: (1, 1),
    Verb.KEEPOPEN: (0, 0),
    Verb.CLOSE: (0, 0),
    Verb.ALARM: (0, 0),
    Verb.PING: (0, 0),
    Verb.STATUS: (0, 0),
}


class ErrorCode(StrEnum):
    SYNTAX = "SYNTAX"  # not a request line (bad id, bytes, characters)
    UNKNOWN_VERB = "UNKNOWN_VERB"
    BAD_ARGUMENT = "BAD_ARGUMENT"  # wrong number or form of arguments
    BAD_FLOOR = "BAD_FLOOR"  # the car does not serve that floor
    NOT_READY = "NOT_READY"  # a request before a successful HELLO
    BAD_VERSION = "BAD_VERSION"  # fatal: no common protocol version
    LINE_TOO_LONG = "LINE_TOO_LONG"  # fatal: the line exceeded MAX_LINE_BYTES
    IDLE_TIMEOUT = "IDLE_TIMEOUT"  # fatal: nothing received for idle_s
    TOO_MANY_CLIENTS = "TOO_MANY_CLIENTS"  # fatal: the device's connection limit
    TOO_MANY_ERRORS = "TOO_MANY_ERRORS"  # fatal: too many bad lines in a row
    INTERNAL = "INTERNAL"  # the device failed to carry the command out


FATAL_CODES = frozenset(
    {
        ErrorCode.BAD_VERSION,
        ErrorCode.LINE_TOO_LONG,
        ErrorCode.IDLE_TIMEOUT,
        ErrorCode.TOO_MANY_CLIENTS,
        ErrorCode.TOO_MANY_ERRORS,
    }
)


class LineError(ValueError):
    """A line that breaks the protocol; `request_id` is ``*`` when no id could be read.

    The one error of this module: every decoder raises it (or returns), whatever the input.
    """

    def __init__(self, code: ErrorCode, message: str, request_id: str = "*") -> None:
        super().__init__(f"{code} {message}")
        self.code = code
        self.message = message
        self.request_id = request_id


@dataclass(frozen=True)
class Request:
    id: str
    verb: Verb
    args: tuple[str, ...] = ()


@dataclass(frozen=True)
class Hello:
    fields: dict[str, str]

    @property
    def versions(self) -> tuple[int, ...]:
        raw = self.fields.get("versions", "")
        return tuple(int(v) for v in raw.split(",") if v.isdigit())


@dataclass(frozen=True)
class Reply:
    id: str
    kind: str  # "ACK" | "PONG" | "ERR"
    fields: dict[str, str] = field(default_factory=dict)
    code: str = ""
    message: str = ""


@dataclass(frozen=True)
class Event:
    fields: dict[str, str]


def decode_line(raw: bytes) -> str:
    """One received line (with or without its LF/CRLF) as text; `LineError` if not ASCII."""
    if len(raw) > MAX_LINE_BYTES:
        raise LineError(ErrorCode.LINE_TOO_LONG, f"a line is at most {MAX_LINE_BYTES} bytes")
    text = raw.removesuffix(b"\n").removesuffix(b"\r").decode("ascii", errors="replace")
    if not _PRINTABLE.match(text):
        raise LineError(ErrorCode.SYNTAX, "only printable ASCII is allowed")
    return text


def format_fields(fields: dict[str, str]) -> str:
    return " ".join(f"{key}={value}" for key, value in fields.items())


def format_line(*parts: str) -> str:
    """Join tokens into one line (without LF); refuses what the peer could not parse."""
    line = " ".join(part for part in parts if part)
    if len(line) + 1 > MAX_LINE_BYTES or not _PRINTABLE.match(line):
        raise ValueError(f"not a valid protocol line: {line[:60]!r}")
    return line


def encode_line(line: str) -> bytes:
    """A line's bytes on the wire, LF added; `LineError` if it is not a valid line."""
    if len(line) + 1 > MAX_LINE_BYTES:
        raise LineError(ErrorCode.LINE_TOO_LONG, f"a line is at most {MAX_LINE_BYTES} bytes")
    if not _PRINTABLE.match(line):
        raise LineError(ErrorCode.SYNTAX, "only printable ASCII is allowed")
    return line.encode("ascii") + b"\n"


def format_error(request_id: str, code: str, message: str) -> str:
    """``<id> ERR <code> <text>``, the text cut so that the line fits in `MAX_LINE_BYTES`."""
    head = f"{request_id} ERR {code}"
    room = MAX_LINE_BYTES - 1 - len(head) - 1
    text = message[: max(room, 0)] if _PRINTABLE.match(message) else "?"
    return f"{head} {text}" if text else head


def format_message(message: Request | Hello | Reply | Event) -> str:
    """The line (without LF) that `parse_request` / `parse_device_line` read back as `message`."""
    if isinstance(message, Request):
        return format_line(message.id, message.verb, *message.args)
    if isinstance(message, Hello):
        return format_line("HELLO", format_fields(message.fields))
    if isinstance(message, Event):
        return format_line("EVENT", format_fields(message.fields))
    if message.kind == "ERR":
        return format_line(message.id, "ERR", message.code) + (
            f" {message.message}" if message.message else ""
        )
    return format_line(message.id, message.kind, format_fields(message.fields))


def _parse_fields(tokens: list[str]) -> dict[str, str]:
    fields: dict[str, str] = {}
    for token in tokens:
        key, sep, value = token.partition("=")
        if not sep or not key:
            raise LineError(ErrorCode.SYNTAX, f"expected key=value, got {token[:40]!r}")
        fields[key] = value
    return fields


def _arguments_valid(verb: Verb, args: tuple[str, ...]) -> bool:
    if verb is Verb.HELLO:  # the version (checked by the device), then at most client=<name>
        return bool(_TOKEN.match(args[0])) and all(_CLIENT.match(a) for a in args[1:])
    return all(_FLOOR.match(a) for a in args)  # FLOOR's floor name; the others take none


def parse_request(line: str) -> Request:
    """A client's request line (already decoded); `LineError` says what is wrong with it."""
    tokens = line.split()
    if not tokens or not _ID.match(tokens[0]):
        raise LineError(ErrorCode.SYNTAX, "expected '<id> <VERB> [arg]' with a numeric id")
    req_id = tokens[0]
    if len(tokens) < 2:
        raise LineError(ErrorCode.SYNTAX, "missing verb", req_id)
    try:
        verb = Verb(tokens[1].upper())
    except ValueError:
        message = f"unknown verb {tokens[1][:20]!r}"
        raise LineError(ErrorCode.UNKNOWN_VERB, message, req_id) from None
    args = tuple(tokens[2:])
    low, high = _ARITY[verb]
    if not low <= len(args) <= high or not _arguments_valid(verb, args):
        raise LineError(ErrorCode.BAD_ARGUMENT, f"{verb} takes {low}..{high} arguments", req_id)
    return Request(req_id, verb, args)


def parse_device_line(line: str) -> Hello | Reply | Event:
    """A device's line (already decoded): greeting, reply or event; `LineError` if neither."""
    tokens = line.split(" ")
    if not tokens or not tokens[0]:
        raise LineError(ErrorCode.SYNTAX, "empty line")
    head = tokens[0]
    if head == "HELLO":
        return Hello(_parse_fields(tokens[1:]))
    if head == "EVENT":
        return Event(_parse_fields(tokens[1:]))
    if (head == "*" or _ID.match(head)) and len(tokens) >= 2:
        kind = tokens[1]
        if kind == "ACK":
            return Reply(head, "ACK", _parse_fields(tokens[2:]))
        if kind == "PONG" and len(tokens) == 2:
            return Reply(head, "PONG")
        if kind == "ERR" and len(tokens) >= 3:
            return Reply(head, "ERR", code=tokens[2], message=" ".join(tokens[3:]))
    raise LineError(ErrorCode.SYNTAX, f"not a device line: {line[:60]!r}")
