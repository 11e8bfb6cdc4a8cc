"""The add-on button device of Rubies et al. 2023, as logic: requests in, replies and events out.

Transport-free and clock-injected, so the TCP server and the MQTT bridge share it. Each client
connection is a `DeviceSession`. The device presses a floor's car button (``FLOOR``), holds and
releases the door-open button (``KEEPOPEN`` / ``CLOSE``) and presses the alarm (``ALARM``).
The door-open button is held while at least one session holds it. Safety, whatever the client
does: a session's hold ends ``max_hold_s`` after its last ``KEEPOPEN``, when the session ends
(connection dropped, idle timeout) or on ``CLOSE``. A device "with feedback" also reports floor,
door and lit buttons; the paper's device reports only what it does itself (``held``).

Admission (docs/device-protocol.md, section 2): at most ``max_clients`` sessions. A newcomer to
a full device takes the slot of a *stale* session (no HELLO yet, or no request accepted for
``idle_s / 2``), the stalest first; `open_session` returns None only when no session is stale.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Callable
from dataclasses import dataclass, field

from elevator_adapters.emulator.simulation import CarSimulation
from elevator_adapters.protocol import (
    MAX_LINE_BYTES,
    PROTOCOL_VERSION,
    SUPPORTED_VERSIONS,
    ErrorCode,
    LineError,
    Request,
    Verb,
    decode_line,
    format_error,
    format_fields,
    format_line,
    parse_request,
)

__all__ = ["COMMAND_LOG", "Device", "DeviceOptions", "DeviceSession"]

log = logging.getLogger(__name__)

COMMAND_LOG = 1000  # accepted commands kept in `Device.commands` (the oldest are dropped)


@dataclass(frozen=True)
class DeviceOptions:
    max_hold_s: float = 30.0  # a hold lapses this long after its last KEEPOPEN
    idle_timeout_s: float = 15.0  # a client silent this long is disconnected
    max_clients: int = 4  # simultaneous sessions (section 2 of the protocol)
    admit_wait_s: float = 0.25  # TCP: a newcomer to a full device waits this long for a slot
    max_bad_lines: int = 8  # consecutive rejected lines before the device hangs up
    ack_delay_s: float = 0.0  # fault injection (TCP server): wait this long before every reply

    def __post_init__(self) -> None:
        if self.max_clients < 1 or self.max_hold_s <= 0 or self.idle_timeout_s <= 0:
            raise ValueError("max_clients must be >= 1, max_hold_s and idle_timeout_s > 0")


@dataclass(eq=False)
class DeviceSession:
    id: int
    send: Callable[[str], None]  # queue one line to this client (never blocks)
    last_rx: float  # the last byte received (TCP) or message (MQTT): the idle timeout
    hang_up: Callable[[], None] = lambda: None  # the transport ends the connection
    last_ok: float = 0.0  # the last request accepted (or the connection): staleness
    ready: bool = False
    hold_until: float | None = None
    bad_lines: int = 0


@dataclass
class Device:
    elevator_id: str
    sim: CarSimulation
    clock: Callable[[], float]  # wall clock for holds and idle timeouts (loop.time)
    feedback: bool = False
    options: DeviceOptions = field(default_factory=DeviceOptions)
    sessions: list[DeviceSession] = field(default_factory=list)
    # (sim t, line) of the accepted commands, the last `COMMAND_LOG` of them at least
    commands: list[tuple[float, str]] = field(default_factory=list)
    _ids: itertools.count[int] = field(default_factory=lambda: itertools.count(1))
    _last_event: str = ""

    def __post_init__(self) -> None:
        """Refuse a car whose lines could not fit in `MAX_LINE_BYTES` (long or many floors)."""
        floors = self.sim.car.params.floors
        longest = max(floors, key=len)
        worst = {"held": "1", "floor": longest, "door": "closing", "lit": ",".join(floors)}
        for line in (self.greeting(), f"999999999 ACK version=1 {format_fields(worst)}"):
            if len(line) + 1 > MAX_LINE_BYTES:
                raise ValueError(
                    f"{self.elevator_id}: a line of {len(line)} bytes: too many floors"
                )

    # -- sessions ----------------------------------------------------------------------------
    def greeting(self) -> str:
        fields = {
            "versions": ",".join(str(v) for v in SUPPORTED_VERSIONS),
            "device": self.elevator_id,
            "floors": ",".join(self.sim.car.params.floors),
            "feedback": "1" if self.feedback else "0",
            "max_hold_s": f"{self.options.max_hold_s:g}",
            "idle_s": f"{self.options.idle_timeout_s:g}",
            "max_line": str(MAX_LINE_BYTES),
            "max_clients": str(self.options.max_clients),
        }
        return format_line("HELLO", format_fields(fields))

    def open_session(
        self,
        send: Callable[[str], None],
        *,
        greet: bool = True,
        hang_up: Callable[[], None] = lambda: None,
    ) -> DeviceSession | None:
        """A new client, evicting the stalest stale session if the device is full.

        None when every slot is taken by a live session: the caller refuses the client
        (`refusal`) or lets it wait. `greet`: send the HELLO line first (TCP); on MQTT it is
        the retained status instead. `hang_up`: how the device ends this client's connection.
        """
        if len(self.sessions) >= self.options.max_clients:
            victim = self.stalest()
            if victim is None:
                return None
            victim.send(format_error("*", ErrorCode.TOO_MANY_CLIENTS, "evicted: stale session"))
            self.close_session(victim)
            victim.hang_up()
        now = self.clock()
        session = DeviceSession(next(self._ids), send, now, hang_up, last_ok=now)
        self.sessions.append(session)
        if greet:
            send(self.greeting())
        return session

    def refusal(self) -> str:
        limit = self.options.max_clients
        return format_error("*", ErrorCode.TOO_MANY_CLIENTS, f"at most {limit} clients")

    def stalest(self) -> DeviceSession | None:
        """The session a newcomer may displace: not ready, or no request accepted for
        ``idle_s / 2`` (the client's keepalive duty); the longest without one first."""
        now, limit = self.clock(), self.options.idle_timeout_s / 2
        stale = [s for s in self.sessions if not s.ready or now - s.last_ok >= limit]
        return min(stale, key=lambda s: (s.ready, s.last_ok), default=None)

    def close_session(self, session: DeviceSession) -> None:
        if session in self.sessions:
            self.sessions.remove(session)
            session.hold_until = None
            self._sync_hold()
            self.emit_event()

    @property
    def held(self) -> bool:
        return any(s.hold_until is not None for s in self.sessions)

    # -- requests ----------------------------------------------------------------------------
    def handle(self, session: DeviceSession, raw: bytes) -> tuple[str, bool]:
        """One received line: the reply to send and whether to hang up after it.

        Events caused by the request go out on the next `emit_event`, after the reply.
        """
        session.last_rx = self.clock()
        try:
            request = parse_request(decode_line(raw))
            reply = self._execute(session, request)
        except LineError as exc:
            session.bad_lines += 1
            fatal = exc.code in {ErrorCode.LINE_TOO_LONG, ErrorCode.BAD_VERSION}
            if session.bad_lines >= self.options.max_bad_lines and not fatal:
                text = f"{session.bad_lines} bad lines"
                return format_error("*", ErrorCode.TOO_MANY_ERRORS, text), True
            return format_error(exc.request_id, exc.code, exc.message), fatal
        session.bad_lines, session.last_ok = 0, session.last_rx
        return reply, False

    def _execute(self, session: DeviceSession, req: Request) -> str:
        if req.verb is Verb.HELLO:
            if not req.args[0].isdigit() or int(req.args[0]) not in SUPPORTED_VERSIONS:
                raise LineError(ErrorCode.BAD_VERSION, "this device speaks version 1", req.id)
            session.ready = True
            return f"{req.id} ACK version={PROTOCOL_VERSION} {self._state_fields()}"
        if not session.ready:
            raise LineError(ErrorCode.NOT_READY, "send HELLO first", req.id)
        if req.verb is Verb.PING:
            return f"{req.id} PONG"
        car = self.sim.car
        if req.verb is Verb.STATUS:
            return f"{req.id} ACK {self._state_fields()}"
        command = f"{req.verb} {' '.join(req.args)}".rstrip()
        self.commands.append((car.t, command))
        # which connection sent what: two controllers driving one car at once show here
        log.info("device %s: session %d: %s", self.elevator_id, session.id, command)
        if len(self.commands) >= 2 * COMMAND_LOG:
            del self.commands[:COMMAND_LOG]
        if req.verb is Verb.FLOOR:
            if req.args[0] not in car.params.floors:
                raise LineError(ErrorCode.BAD_FLOOR, f"floor {req.args[0]} is not served", req.id)
            car.press_car_call(req.args[0])
        elif req.verb is Verb.KEEPOPEN:
            session.hold_until = self.clock() + self.options.max_hold_s
            self._sync_hold()
            return f"{req.id} ACK held=1 expires_s={self.options.max_hold_s:g}"
        elif req.verb is Verb.CLOSE:
            session.hold_until = None
            self._sync_hold()
        elif req.verb is Verb.ALARM:
            car.press_alarm()
        return f"{req.id} ACK {self._state_fields()}"

    # -- time and events ---------------------------------------------------------------------
    def tick(self) -> list[DeviceSession]:
        """Lapse holds, hang up on idle clients (returned), emit events."""
        now = self.clock()
        idle = [s for s in self.sessions if now - s.last_rx > self.options.idle_timeout_s]
        for session in idle:
            text = f"nothing received for {now - session.last_rx:.1f} s"
            session.send(format_error("*", ErrorCode.IDLE_TIMEOUT, text))
            self.close_session(session)
            session.hang_up()
        for session in self.sessions:
            if session.hold_until is not None and now >= session.hold_until:
                session.hold_until = None
        self._sync_hold()
        self.emit_event()
        return idle

    def _sync_hold(self) -> None:
        self.sim.car.set_door_hold(self.held)

    def _state_fields(self) -> str:
        car = self.sim.car
        fields = {"held": "1" if self.held else "0"}
        if self.feedback:
            fields["floor"] = car.level_floor or "-"
            fields["door"] = str(car.door)
            fields["lit"] = ",".join(sorted(car.lit_floors, key=car.index)) or "-"
        return format_fields(fields)

    def emit_event(self) -> None:
        """Send ``EVENT`` to every ready client when the reported state changed."""
        line = f"EVENT {self._state_fields()}"
        if line != self._last_event:
            self._last_event = line
            for session in list(self.sessions):
                if session.ready:
                    session.send(line)
