"""The add-on button device of Rubies et al. 2023, as logic: requests in, replies and events out.

Transport-free and clock-injected, so the TCP server and the MQTT bridge share it. Each client
connection is a `DeviceSession`. The device presses a floor's car button (``FLOOR``), holds and
releases the door-open button (``KEEPOPEN`` / ``CLOSE``) and presses the alarm (``ALARM``).
The door-open button is held while at least one session holds it. Safety, whatever the client
does: a session's hold ends ``max_hold_s`` after its last ``KEEPOPEN``, when the session ends
(connection dropped, idle timeout) or on ``CLOSE``. A device "with feedback" also reports floor,
door and lit buttons; the paper's device reports only what it does itself (``held``).
"""

from __future__ import annotations

import itertools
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
    format_fields,
    format_line,
    parse_request,
)

__all__ = ["Device", "DeviceOptions", "DeviceSession"]


@dataclass(frozen=True)
class DeviceOptions:
    max_hold_s: float = 30.0  # a hold lapses this long after its last KEEPOPEN
    idle_timeout_s: float = 15.0  # a client silent this long is disconnected
    max_clients: int = 4
    max_bad_lines: int = 8  # consecutive rejected lines before the device hangs up
    ack_delay_s: float = 0.0  # fault injection (TCP server): wait this long before every reply


@dataclass(eq=False)
class DeviceSession:
    id: int
    send: Callable[[str], None]  # queue one line to this client (never blocks)
    last_rx: float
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
    commands: list[tuple[float, str]] = field(default_factory=list)  # (sim t, line) accepted
    _ids: itertools.count[int] = field(default_factory=lambda: itertools.count(1))
    _last_event: str = ""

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
        }
        return format_line("HELLO", format_fields(fields))

    def open_session(
        self, send: Callable[[str], None], *, greet: bool = True
    ) -> DeviceSession | None:
        """A new client; None (after telling it why) when the device has no room for it.

        `greet`: send the HELLO line first (TCP); on MQTT it is the retained status instead.
        """
        if len(self.sessions) >= self.options.max_clients:
            send(f"* ERR {ErrorCode.TOO_MANY_CLIENTS} at most {self.options.max_clients} clients")
            return None
        session = DeviceSession(next(self._ids), send, self.clock())
        self.sessions.append(session)
        if greet:
            send(self.greeting())
        return session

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
                return f"* ERR {ErrorCode.TOO_MANY_ERRORS} {session.bad_lines} bad lines", True
            return f"{exc.request_id} ERR {exc.code} {exc.message}", fatal
        session.bad_lines = 0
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
        self.commands.append((car.t, f"{req.verb} {' '.join(req.args)}".rstrip()))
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
        """Lapse holds, find idle clients (returned: the caller hangs up), emit events."""
        now = self.clock()
        idle = [s for s in self.sessions if now - s.last_rx > self.options.idle_timeout_s]
        for session in idle:
            session.send(
                f"* ERR {ErrorCode.IDLE_TIMEOUT} nothing received for {now - session.last_rx:.1f} s"
            )
            self.close_session(session)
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
            for session in self.sessions:
                if session.ready:
                    session.send(line)
