"""The one interface the broker uses to command an elevator's button device.

An `ElevatorAdapter` presses a floor's car button, holds and releases the door-open button
(the paper's ``KeepOpen`` and ``Close``), presses the alarm, and reports a `DeviceState`:
its health, whether the door button is held and, for cars with feedback, floor and door.
It is an async context manager: entering starts connecting (in the background: commands wait
for the connection up to their timeout), leaving calls `aclose`. Commands raise
`elevator_adapters.exceptions.AdapterError` subclasses and nothing else.

Health, for the broker to act on: ``connecting`` (never connected yet), ``connected``,
``degraded`` (connection lost or a command timed out; reconnecting), ``unavailable`` (no
working connection for `AdapterOptions.unavailable_after_s`; commands fail at once; the adapter
keeps retrying and returns to ``connected`` by itself), ``closed``. Take a car out of
assignment unless it is ``connected``.

`elevator_adapters.factory.open_adapter` builds the adapter a site file names.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import AsyncIterator
from dataclasses import dataclass
from enum import StrEnum
from types import TracebackType
from typing import Self

from site_model import DoorState

__all__ = [
    "AdapterHealth",
    "AdapterOptions",
    "Capabilities",
    "DeviceState",
    "DoorState",
    "ElevatorAdapter",
]


class AdapterHealth(StrEnum):
    CONNECTING = "connecting"
    CONNECTED = "connected"
    DEGRADED = "degraded"
    UNAVAILABLE = "unavailable"
    CLOSED = "closed"


@dataclass(frozen=True)
class Capabilities:
    floor_feedback: bool
    door_feedback: bool
    max_hold_s: float  # the device drops a hold this long after it was last asserted


@dataclass(frozen=True)
class DeviceState:
    health: AdapterHealth
    door_held: bool  # the door-open button is held by the device
    pressed_floors: frozenset[str]  # floor buttons lit, if the device knows (feedback only)
    floor: str | None  # only with floor feedback: the floor the car is level with
    door: DoorState  # unknown without door feedback
    last_error: str | None
    since: float  # time.monotonic() of the last health change

    @classmethod
    def initial(cls, health: AdapterHealth = AdapterHealth.CONNECTING) -> DeviceState:
        return cls(health, False, frozenset(), None, DoorState.unknown, None, time.monotonic())


@dataclass(frozen=True)
class AdapterOptions:
    """Timing and bounds of an adapter; defaults suit a building LAN."""

    connect_timeout_s: float = 3.0  # TCP connect (or MQTT connect) plus the device's HELLO
    command_timeout_s: float = 2.0  # from the call to the acknowledgement, queueing included
    keepalive_s: float = 5.0  # PING after this long without sending anything
    unavailable_after_s: float = 5.0  # degraded/connecting this long -> unavailable
    backoff_initial_s: float = 0.1
    backoff_max_s: float = 5.0
    backoff_jitter: float = 0.2  # +/- fraction of each backoff delay
    queue_size: int = 32  # commands waiting for a connection or for their turn
    hold_renew_fraction: float = 0.5  # re-send KEEPOPEN after this fraction of max_hold_s
    default_max_hold_s: float = 30.0  # until the device's HELLO says otherwise
    client_name: str = "broker"
    mqtt_client_id: str | None = None  # MQTT only; default: unique per adapter instance


class ElevatorAdapter(ABC):
    """One car's button device. Use ``async with open_adapter(spec) as adapter:``."""

    elevator_id: str
    capabilities: Capabilities

    async def __aenter__(self) -> Self:
        self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()

    @abstractmethod
    def start(self) -> None:
        """Start connecting in the background (idempotent; needs a running event loop)."""

    @abstractmethod
    async def press_floor(self, floor: str) -> None:
        """Press `floor`'s car button. The device sits in the car: calling the car to a floor
        (paper: ``send_elevator(E1, Floor2)`` from floor 2) is this same press."""

    @abstractmethod
    async def hold_door(self) -> None:
        """Hold the door-open button (KeepOpen). The hold is an intent kept by the adapter:
        re-asserted after a reconnect and renewed before the device's max hold time, until
        `release_door` or `aclose`, even when this call raised a timeout."""

    @abstractmethod
    async def release_door(self) -> None:
        """Release the door-open button (Close). The intent is dropped even if this raises;
        the device itself drops holds of a lost connection."""

    @abstractmethod
    async def alarm(self) -> None:
        """Press the alarm button."""

    @property
    @abstractmethod
    def state(self) -> DeviceState: ...

    @abstractmethod
    def changes(self) -> AsyncIterator[DeviceState]:
        """Every new `DeviceState` from now on; ends after the ``closed`` one. Several
        consumers may iterate at once; a consumer far behind loses the oldest states."""

    @abstractmethod
    async def aclose(self) -> None:
        """Release a held door (best effort), close the connection, stop reconnecting."""
