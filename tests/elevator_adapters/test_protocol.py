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
    Request,
    Verb,
    decode_line,
    encode_line,
    format_error,
    format_line,
    format_message,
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
        ("8 HELLO 1 foo=bar", ErrorCode.BAD_ARGUMENT, "8"),  # only client= (section 6)
        ("9 HELLO 1 client=", ErrorCode.BAD_ARGUMENT, "9"),
        ("10 HELLO 1 client=a client=b", ErrorCode.BAD_ARGUMENT, "10"),
        ("11 FLOOR a=b", ErrorCode.BAD_ARGUMENT, "11"),
        ("12 FLOOR 1,2", ErrorCode.BAD_ARGUMENT, "12"),
        ("13 FLOOR " + "9" * 65, ErrorCode.BAD_ARGUMENT, "13"),  # floor names: 1-64 chars
        ("14 KEEPOPEN client=x", ErrorCode.BAD_ARGUMENT, "14"),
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


# -- fuzzing: any input decodes or raises LineError; what is encoded decodes back ------------

_PRINTABLE = st.text(st.characters(min_codepoint=0x20, max_codepoint=0x7E), max_size=520)
_NAME = st.text("ABCXYZabcxyz0189_.+-", min_size=1, max_size=64)
_ID = st.integers(0, 999_999_999).map(str)
_VALUE = st.text(st.characters(min_codepoint=0x21, max_codepoint=0x7E), max_size=30)
_KEY = _VALUE.filter(lambda k: k and "=" not in k)
_FIELDS = st.dictionaries(_KEY, _VALUE, max_size=6)


@given(st.binary(max_size=1200) | _PRINTABLE.map(str.encode))
def test_any_bytes_decode_or_raise_line_error(raw: bytes) -> None:
    """Whatever arrives: a request, a device line, or `LineError`, never anything else."""
    try:
        text = decode_line(raw)
    except LineError:
        return
    assert len(raw) <= MAX_LINE_BYTES and text.isascii() and text.isprintable()
    for parse in (parse_request, parse_device_line):
        with contextlib.suppress(LineError):
            parse(text)


@given(_PRINTABLE)
def test_any_text_parses_or_raises_line_error(text: str) -> None:
    for parse in (parse_request, parse_device_line):
        with contextlib.suppress(LineError):
            parse(text)


requests = st.one_of(
    st.builds(
        Request,
        _ID,
        st.just(Verb.HELLO),
        st.tuples(st.just("1")) | st.tuples(st.just("1"), _NAME.map("client={}".format)),
    ),
    st.builds(Request, _ID, st.just(Verb.FLOOR), st.tuples(_NAME)),
    st.builds(Request, _ID, st.sampled_from([v for v in Verb if v not in {"HELLO", "FLOOR"}])),
)


@given(requests)
def test_requests_round_trip(request: Request) -> None:
    wire = encode_line(format_message(request))
    assert wire.endswith(b"\n") and len(wire) <= MAX_LINE_BYTES
    assert parse_request(decode_line(wire)) == request


device_lines = st.one_of(
    st.builds(Hello, _FIELDS),
    st.builds(Event, _FIELDS),
    st.builds(Reply, _ID | st.just("*"), st.just("ACK"), _FIELDS),
    st.builds(Reply, _ID, st.just("PONG")),
    st.builds(
        Reply,
        _ID | st.just("*"),
        st.just("ERR"),
        code=st.sampled_from(list(ErrorCode)).map(str),
        message=_PRINTABLE.map(lambda m: m[:200]),
    ),
)


@given(device_lines)
def test_device_lines_round_trip(message: Hello | Reply | Event) -> None:
    assert parse_device_line(decode_line(encode_line(format_message(message)))) == message


@given(_ID | st.just("*"), st.sampled_from(list(ErrorCode)), _PRINTABLE)
def test_error_replies_always_fit_in_a_line(req_id: str, code: ErrorCode, text: str) -> None:
    line = format_error(req_id, code, text)
    reply = parse_device_line(decode_line(encode_line(line)))
    assert isinstance(reply, Reply) and (reply.id, reply.code) == (req_id, code)


def test_encode_line_refuses_what_a_peer_could_not_read() -> None:
    assert encode_line("1 PING") == b"1 PING\n"
    for bad in ("x" * MAX_LINE_BYTES, "a\nb", "café"):
        with pytest.raises(LineError):
            encode_line(bad)
