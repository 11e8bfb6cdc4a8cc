"""The wire format, pure: what parses, what is refused and with which code."""

from __future__ import annotations

import contextlib

import pytest
from hypothesis import given
from hypothesis import strategies as st

from elevator_adapters.protocol import (
    MAX_LINE_BYTES,
    ErrorCode,
    Event,
    Hello,
    LineError,
    Reply,
    Verb,
    decode_line,
    format_line,
    parse_device_line,
    parse_request,
)


@pytest.mark.parametrize(
    ("line", "verb", "args"),
    [
        ("1 HELLO 1", Verb.HELLO, ("1",)),
        ("2 HELLO 1 client=broker", Verb.HELLO, ("1", "client=broker")),
        ("3 FLOOR -1", Verb.FLOOR, ("-1",)),
        ("44 keepopen", Verb.KEEPOPEN, ()),
        ("5  CLOSE", Verb.CLOSE, ()),
        ("999999999 ALARM", Verb.ALARM, ()),
        ("7 PING", Verb.PING, ()),
    ],
)
def test_requests_parse(line: str, verb: Verb, args: tuple[str, ...]) -> None:
    request = parse_request(line)
    assert (request.verb, request.args) == (verb, args)


@pytest.mark.parametrize(
    ("line", "code", "req_id"),
    [
        ("", ErrorCode.SYNTAX, "*"),
        ("FLOOR 2", ErrorCode.SYNTAX, "*"),
        ("1234567890 PING", ErrorCode.SYNTAX, "*"),
        ("12", ErrorCode.SYNTAX, "12"),
        ("3 JUMP", ErrorCode.UNKNOWN_VERB, "3"),
        ("4 FLOOR", ErrorCode.BAD_ARGUMENT, "4"),
        ("5 FLOOR 1 2", ErrorCode.BAD_ARGUMENT, "5"),
        ("6 PING now", ErrorCode.BAD_ARGUMENT, "6"),
        ("7 FLOOR a/b", ErrorCode.BAD_ARGUMENT, "7"),
    ],
)
def test_bad_requests_are_refused_with_a_code(line: str, code: ErrorCode, req_id: str) -> None:
    with pytest.raises(LineError) as info:
        parse_request(line)
    assert (info.value.code, info.value.request_id) == (code, req_id)


def test_decode_line_limits() -> None:
    assert decode_line(b"1 PING\r\n") == "1 PING"
    assert decode_line(b"a" * (MAX_LINE_BYTES - 1) + b"\n") == "a" * (MAX_LINE_BYTES - 1)
    with pytest.raises(LineError) as info:
        decode_line(b"a" * MAX_LINE_BYTES + b"\n")
    assert info.value.code is ErrorCode.LINE_TOO_LONG
    for garbage in (b"\x00\x01\n", b"caf\xc3\xa9\n", b"\xff\n", b"a\tb\n"):
        with pytest.raises(LineError):
            decode_line(garbage)


def test_device_lines_parse() -> None:
    hello = parse_device_line("HELLO versions=1,2 device=E1 floors=-1,0")
    assert isinstance(hello, Hello) and hello.versions == (1, 2)
    assert parse_device_line("3 ACK held=1 expires_s=30") == Reply(
        "3", "ACK", {"held": "1", "expires_s": "30"}
    )
    assert parse_device_line("4 PONG") == Reply("4", "PONG")
    assert parse_device_line("* ERR IDLE_TIMEOUT nothing for 15 s") == Reply(
        "*", "ERR", code="IDLE_TIMEOUT", message="nothing for 15 s"
    )
    assert parse_device_line("EVENT held=0 floor=-") == Event({"held": "0", "floor": "-"})
    for bad in ("", "ACK", "5 NACK", "5 PONG extra", "EVENT held", "x ACK"):
        with pytest.raises(ValueError):
            parse_device_line(bad)


def test_format_line_refuses_what_a_peer_could_not_read() -> None:
    assert format_line("1", "FLOOR", "2") == "1 FLOOR 2"
    with pytest.raises(ValueError):
        format_line("1", "FLOOR", "x" * MAX_LINE_BYTES)
    with pytest.raises(ValueError):
        format_line("1", "FLOOR", "é")


@given(st.binary(max_size=600))
def test_arbitrary_bytes_never_crash_the_parser(raw: bytes) -> None:
    with contextlib.suppress(LineError):
        parse_request(decode_line(raw))
