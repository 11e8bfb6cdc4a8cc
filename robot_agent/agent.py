"""The robot agent: the paper's elevator procedure (Tables 2-4) as an async state machine.

`Agent.take_elevator(origin, destination)` runs one ride on top of the pure ride procedure
(`robot_agent.procedure.RideProcedure`): it asks the broker (`Broker`, the zenoh robot API,
docs/robot-api.md) for the ride from the hall of the origin floor, follows the ride's
instruction as the broker publishes it (and as it re-reads it every `Bounds.poll_s`), feeds the
procedure what the robot's own senses say (`Body`: the door of its car from its LIDAR, the car
crowded or not, its height from barometer and IMU), sends the procedure's reports, and carries
out its actions on the body. It drives in or out only when the broker says ``enter``/``exit``
**and** its own door detector reads the door fully open.

Every wait is bounded (`Bounds`, in the robot's control seconds) and has a recovery:

- one query to the broker: `query_timeout_s`, `query_tries` times; asked again with the same
  request id (every query is idempotent or a read); still no answer: the ride is given up;
- a car, at the hall: `car_wait_s`; the ride is cancelled (``no car``), the mission asks again;
- the door fully open, told to enter: `door_wait_s`; cancelled (``door not seen open``);
- driving into the car: `transfer_s`; it backs out to the hall, cancelled (``could not enter``);
- ``exit``, in the car: `ride_s`; an alert for operators, and it stays (never leaves untold);
- the door fully open, told to exit: `door_wait_s`; an alert, it keeps waiting in the car;
- driving out of the car: `transfer_s`; an alert, it keeps trying;
- the ride's end after ``exited``: `done_wait_s`; it goes on (the broker ends it by lease).

Alerts go to `Agent.alerts`, the log, and the broker (`P/robots/<id>/alerts`), which keeps them
in its audit log and shows them to operators on its event stream.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import TypeVar

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from fleet_tasks import Clock, cancel_and_wait
from robot_agent import procedure as proc
from robot_agent.link_views import BrokerError, BrokerUnreachable
from robot_agent.ports import Body, Broker, RideView

__all__ = ["STUCK_ALERTS", "Agent", "Bounds", "RideOutcome"]

log = logging.getLogger(__name__)
T = TypeVar("T")
# the alerts of a ride past a bound it cannot recover from alone (counted in `Agent.stuck`)
STUCK_ALERTS = frozenset({"ride", "exit_door", "exiting", "stranded"})


class Bounds(BaseSettings):
    """How long each wait may last (control seconds) and how often the agent acts; each can be
    set in the environment as ``ROBOT_AGENT_<NAME>`` (docs/robot-agent.md)."""

    model_config = SettingsConfigDict(env_prefix="ROBOT_AGENT_", frozen=True, extra="ignore")

    period_s: float = Field(0.1, gt=0, le=5, description="one step of the state machine")
    poll_s: float = Field(1.0, gt=0, le=60, description="the ride re-read without a publication")
    heartbeat_s: float = Field(3.0, gt=0, le=60, description="a third of the default lease")
    query_timeout_s: float = Field(3.0, gt=0, le=60, description="one query to the broker")
    query_tries: int = Field(5, ge=1, le=100, description="tries of one query")
    car_wait_s: float = Field(300.0, gt=0, description="at the hall, for a car")
    door_wait_s: float = Field(20.0, gt=0, description="told to move, for the door fully open")
    transfer_s: float = Field(45.0, gt=0, description="driving into or out of the car")
    ride_s: float = Field(600.0, gt=0, description="in the car, for `exit`")
    done_wait_s: float = Field(30.0, gt=0, description="after `exited`, for the ride's end")


@dataclass
class RideOutcome:
    ride_id: str | None
    destination: str
    state: str  # the ride's last state (completed, cancelled, failed, expired, ...)
    entered: bool = False
    exited: bool = False
    reason: str = ""
    stays: int = 0  # door openings in the car it was told to stay at

    @property
    def completed(self) -> bool:
        return self.state == "completed"


@dataclass
class _Ride:
    """One ride in progress: the procedure and its timers."""

    view: RideView
    procedure: proc.RideProcedure
    phase_since: float
    waiting_since: float | None = None  # a drive waiting for the door to open fully
    drive: asyncio.Task[bool] | None = None
    pending: proc.Action | None = None
    arrived: bool = False
    entered: bool = False
    exited: bool = False
    stays: int = 0
    polled_at: float = 0.0
    alerted: set[str] = field(default_factory=set)

    def outcome(self, reason: str = "") -> RideOutcome:
        v = self.view
        return RideOutcome(
            v.id, v.destination, v.state, self.entered, self.exited, reason, self.stays
        )


class GaveUp(Exception):
    """The ride is abandoned; the message says why."""


class Refused(GaveUp):
    """The broker answered with an error (`BrokerError` in ``__cause__``)."""


class Agent:
    def __init__(
        self,
        robot_id: str,
        broker: Broker,
        body: Body,
        clock: Clock,
        bounds: Bounds | None = None,
    ) -> None:
        self.robot_id, self.broker, self.body, self.clock = robot_id, broker, body, clock
        self.bounds = bounds or Bounds()
        self.alerts: list[str] = []
        self.stuck = 0  # rides past a bound they cannot recover from (`STUCK_ALERTS`)
        self.ride_id: str | None = None  # the ride under way
        self.status = "idle"
        self._requests = 0
        self._beat_at = float("-inf")
        self._published: dict[str, RideView] = {}  # each ride as last published
        self._listener: asyncio.Task[None] | None = None

    async def start(self) -> None:
        """Listen to this robot's rides as the broker publishes them."""
        if self._listener is None:
            self._listener = asyncio.create_task(self._listen(), name=f"{self.robot_id}-rides")

    async def aclose(self) -> None:
        if self._listener is not None:
            await cancel_and_wait(self._listener)
            self._listener = None

    async def _listen(self) -> None:
        async with self.broker.rides() as feed:
            async for ride in feed:
                self._published[ride.id] = ride

    # -- one ride -------------------------------------------------------------------------
    async def take_elevator(self, origin: str, destination: str) -> RideOutcome:
        """Ride from the hall of `origin` (the robot is there) to `destination`."""
        self._requests += 1
        request_id = f"{self.robot_id}-{int(self.clock.to_wall(self.clock.now()))}-{self._requests}"
        try:
            view, _ = await self._query(
                lambda: self.broker.request_ride(request_id, origin, destination, at_hall=True)
            )
        except GaveUp as exc:
            return RideOutcome(None, destination, "not_requested", reason=str(exc))
        procedure, _ = proc.RideProcedure.start(at_hall=True)
        ride = _Ride(view, procedure, phase_since=self.clock.now())
        self.ride_id = view.id
        self.status = f"ride {view.id}: {procedure.phase}"
        try:
            return await self._follow(ride)
        finally:
            if ride.drive is not None:
                await cancel_and_wait(ride.drive)

    async def _follow(self, ride: _Ride) -> RideOutcome:
        while True:
            await self.clock.sleep(self.bounds.period_s)
            now = self.clock.now()
            await self._keep_alive(now)
            await self._refresh(ride, now)
            before = ride.procedure.phase
            ride.procedure, output = ride.procedure.step(self._ride_view(ride), self._seen(ride))
            ride.arrived = False
            if ride.procedure.phase is not before:
                ride.phase_since, ride.waiting_since = now, None
                self.status = f"ride {ride.view.id}: {ride.procedure.phase}"
            try:
                for report in output.reports:
                    await self._report(ride, report)
                for action in output.actions:
                    ride.pending = action
                await self._act(ride, now)
                if ride.procedure.phase is proc.Phase.over:
                    return await self._over(ride)
                await self._bounds(ride, now)
            except GaveUp as exc:
                return await self._give_up(ride, str(exc))

    def _ride_view(self, ride: _Ride) -> proc.RideView:
        try:
            instruction = proc.Instruction(ride.view.instruction)
        except ValueError:  # an instruction of a newer broker: wait as told nothing new
            instruction = proc.Instruction.wait_at_hall
        return proc.RideView(instruction, ride.view.state)

    def _seen(self, ride: _Ride) -> proc.Seen:
        car = ride.view.elevator_id
        sight = self.body.door(car) if car else None
        at_its_door = ride.procedure.phase is not proc.Phase.at_hall or (
            car is not None and self.body.at_waypoint == self.body.hall_waypoint(car)
        )
        return proc.Seen(
            door_open=sight.ajar if sight is not None and at_its_door else None,
            arrived=ride.arrived,
            crowded=bool(sight and sight.crowded and sight.open),
            height_m=self.body.height_m(),
        )

    async def _refresh(self, ride: _Ride, now: float) -> None:
        """The ride as last published, re-read from the broker every `poll_s`."""
        published = self._published.pop(ride.view.id, None)
        if published is not None and published.updated_at >= ride.view.updated_at:
            ride.view = published
        if now - ride.polled_at >= self.bounds.poll_s:
            ride.polled_at = now
            try:
                ride.view = await self._query(lambda: self.broker.ride(ride.view.id))
            except GaveUp as exc:
                await self._alert(ride, "unreachable", f"cannot read ride {ride.view.id}: {exc}")

    async def _report(self, ride: _Ride, report: proc.Report) -> None:
        """Send one report; one the ride has moved past (a 409: a sighting or `crowded` in a
        state that takes none) changes nothing, and the ride is re-read at the next step."""
        try:
            await self._send(ride, report)
        except Refused as exc:
            cause = exc.__cause__
            if not (isinstance(cause, BrokerError) and cause.status == 409):
                raise
            log.info("%s: %s not taken in ride %s: %s", self.robot_id, report, ride.view.id, cause)
            ride.polled_at = float("-inf")

    async def _send(self, ride: _Ride, report: proc.Report) -> None:
        ride_id = ride.view.id
        if isinstance(report, proc.ProgressReport):
            progress = report.progress.value
            ride.view = await self._query(lambda: self.broker.progress(ride_id, progress))
            ride.entered |= report.progress is proc.Progress.entered
            ride.exited |= report.progress is proc.Progress.exited
        else:
            kind, value = report.observation.value, report.value
            ride.view = await self._query(lambda: self.broker.observe(ride_id, kind, value))
            opening = report.observation is proc.ObservationKind.door_opening
            ride.stays += opening and ride.view.instruction == "stay_in_car"

    async def _act(self, ride: _Ride, now: float) -> None:
        """Start the pending action once it may start; note a finished drive."""
        if ride.drive is not None and ride.drive.done():
            ok = ride.drive.result()
            ride.drive = None
            phase = ride.procedure.phase
            if ok:
                ride.arrived = True
            elif phase is proc.Phase.entering:
                await self.body.drive_out_of(ride.view.elevator_id or "", self.body.floor)
                raise GaveUp("could not enter the car")
            elif phase is proc.Phase.exiting:
                await self._alert(ride, "blocked", "blocked driving out of the car; trying again")
                ride.pending = proc.DriveTo(proc.Waypoint.outside)
            # at the hall, a drive to its car's door that failed is tried again (`_reposition`)
        action = ride.pending
        if action is None or ride.drive is not None:
            await self._reposition(ride)
            return
        car = ride.view.elevator_id or ""
        if isinstance(action, proc.TurnToDoor):
            ride.pending = None
            await self.body.turn_to_door(car)
            return
        sight = self.body.door(car)
        if sight is None or not sight.open:  # never into or out of a door not fully open
            ride.waiting_since = ride.waiting_since if ride.waiting_since is not None else now
            return
        ride.pending, ride.waiting_since = None, None
        if action.waypoint is proc.Waypoint.inside:
            ride.drive = asyncio.create_task(self.body.drive_into(car))
        else:
            floor = ride.view.target or ride.view.destination  # the broker's verified stop
            ride.drive = asyncio.create_task(self.body.drive_out_of(car, floor))

    async def _reposition(self, ride: _Ride) -> None:
        """At the hall: the broker gave it a car whose door is elsewhere in the hall."""
        car = ride.view.elevator_id
        if ride.procedure.phase is not proc.Phase.at_hall or car is None or ride.drive is not None:
            return
        waypoint = self.body.hall_waypoint(car)
        if self.body.at_waypoint != waypoint:
            ride.drive = asyncio.create_task(self.body.drive_to_waypoint(waypoint))

    async def _bounds(self, ride: _Ride, now: float) -> None:
        b, phase = self.bounds, ride.procedure.phase
        in_phase = now - ride.phase_since
        waiting = now - ride.waiting_since if ride.waiting_since is not None else 0.0
        if phase is proc.Phase.at_hall:
            if ride.view.instruction != "enter" and in_phase > b.car_wait_s:
                raise GaveUp(f"no car in {b.car_wait_s:g} s")
        elif phase is proc.Phase.entering:
            if ride.pending is not None and waiting > b.door_wait_s:
                raise GaveUp(f"door not seen open in {b.door_wait_s:g} s ({self._sight(ride)})")
            if ride.drive is not None and in_phase > b.transfer_s:
                await cancel_and_wait(ride.drive)
                ride.drive = None
                await self.body.drive_out_of(ride.view.elevator_id or "", self.body.floor)
                raise GaveUp(f"could not enter the car in {b.transfer_s:g} s")
        elif phase is proc.Phase.inside:
            if ride.pending is not None and waiting > b.door_wait_s:
                await self._alert(ride, "exit_door", "told to exit, the door is not open")
            elif in_phase > b.ride_s:
                await self._alert(ride, "ride", f"no exit after {b.ride_s:g} s in the car")
        elif phase is proc.Phase.exiting and in_phase > b.transfer_s:
            await self._alert(ride, "exiting", f"not out of the car after {b.transfer_s:g} s")
        elif phase is proc.Phase.out and in_phase > b.done_wait_s:
            ride.procedure = proc.RideProcedure(proc.Phase.over)

    def _sight(self, ride: _Ride) -> str:
        """What the robot sees of its ride's door and where it stands (a give-up's reason)."""
        sight = self.body.door(car := ride.view.elevator_id or "")
        read = "none in view" if sight is None else "open" if sight.open else {
            True: "two thirds open", False: "closed", None: "partly open"}[sight.ajar]  # fmt: skip
        return f"{car or 'no car'}: the door {read}, at {self.body.at_waypoint}; the broker \
says '{ride.view.instruction}', ride {ride.view.state}"

    async def _over(self, ride: _Ride) -> RideOutcome:
        reason = ""
        if ride.procedure.stranded:  # the broker ended the ride with the robot in the car
            reason = f"ride ended ({ride.view.state}) with the robot in the car"
            await self._alert(ride, "stranded", reason)
        return ride.outcome(reason)

    async def _give_up(self, ride: _Ride, reason: str) -> RideOutcome:
        log.warning("%s: giving ride %s up: %s", self.robot_id, ride.view.id, reason)
        try:
            ride.view = await self._query(
                lambda: self.broker.cancel(ride.view.id, f"robot gave up: {reason}")
            )
        except GaveUp as exc:
            await self._alert(ride, "cancel", f"cannot cancel ride {ride.view.id}: {exc}")
        return ride.outcome(reason)

    # -- the broker -----------------------------------------------------------------------
    async def _keep_alive(self, now: float) -> None:
        if now - self._beat_at < self.bounds.heartbeat_s:
            return
        self._beat_at = now
        try:
            await self._bounded(self.broker.heartbeat())
        except Exception as exc:  # the next step tries again; the lease outlives a few misses
            log.info("%s: heartbeat failed: %s", self.robot_id, exc)

    async def _bounded(self, call: Awaitable[T]) -> T:
        """`call`, cancelled after `query_timeout_s` of control time."""
        return await asyncio.wait_for(call, self.bounds.query_timeout_s / self.clock.speedup)

    async def _query(self, call: Callable[[], Awaitable[T]]) -> T:
        """A query, asked again on a lost answer (every query is idempotent or re-readable);
        an error answer of the broker is final and raised."""
        last: Exception | None = None
        for attempt in range(self.bounds.query_tries):
            try:
                return await self._bounded(call())
            except (TimeoutError, ConnectionError) as exc:
                last = exc
            except Exception as exc:
                if not _transient(exc):
                    raise Refused(f"the broker refused: {exc}") from exc
                last = exc
            await self.clock.sleep(min(0.5 * 2**attempt, 5.0))
        raise GaveUp(f"no answer after {self.bounds.query_tries} tries: {last}")

    async def alert(self, message: str) -> None:
        """Tell the operators (and the log) something the robot cannot solve alone."""
        await self._alert(None, "", message)

    async def _alert(self, ride: _Ride | None, key: str, message: str) -> None:
        if ride is not None:
            if key in ride.alerted:
                return
            ride.alerted.add(key)
            self.stuck += key in STUCK_ALERTS
        log.warning("alert: %s: %s", self.robot_id, message)
        self.alerts.append(message)
        try:
            await self._bounded(self.broker.alert(message, ride.view.id if ride else None))
        except Exception as exc:  # the log has it; the broker may be what is down
            log.info("%s: alert not delivered: %s", self.robot_id, exc)


def _transient(exc: Exception) -> bool:
    """An error a second try may not meet: the broker unreachable, stopping or overloaded."""
    if isinstance(exc, BrokerUnreachable):
        return True
    return isinstance(exc, BrokerError) and exc.status >= 500
