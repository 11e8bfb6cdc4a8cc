"""What a transport gives the protocol client, and pure helpers of the client.

A transport (TCP, MQTT) provides a `Link`: one open connection carrying protocol lines, whose
methods raise only `elevator_adapters.exceptions.AdapterError`s. `LinkState` is the client's
explicit connection state (after aioesphomeapi's ``ReconnectLogic``). The functions decode
what a device reports into adapter state, and compute the reconnect backoff; no I/O.
"""

from __future__ import annotations

import random
from abc import ABC, abstractmethod
from enum import StrEnum

from elevator_adapters.base import AdapterOptions, Capabilities, DoorState
from elevator_adapters.exceptions import ProtocolError
from elevator_adapters.protocol import Hello

__all__ = [
    "Link",
    "LinkState",
    "backoff_delay",
    "capabilities_from_hello",
    "hold_expiry",
    "idle_seconds",
    "state_changes",
]


class LinkState(StrEnum):
    DISCONNECTED = "disconnected"  # not started yet
    CONNECTING = "connecting"
    HANDSHAKING = "handshaking"
    READY = "ready"
    BACKOFF = "backoff"  # waiting before the next attempt
    CLOSED = "closed"


class Link(ABC):
    """One open connection to a device."""

    @abstractmethod
    async def send(self, line: str) -> None: ...

    @abstractmethod
    async def receive(self) -> str:
        """The next line from the device (decoded, without its LF)."""

    @abstractmethod
    async def close(self) -> None: ...


def backoff_delay(tries: int, options: AdapterOptions, rng: random.Random | None = None) -> float:
    """Seconds to wait before attempt ``tries + 1``: doubling from the initial delay, capped,
    with +/- ``backoff_jitter`` so that many adapters do not reconnect in step."""
    delay = min(options.backoff_max_s, options.backoff_initial_s * 2 ** min(tries, 30))
    jitter = (rng or random).uniform(-1.0, 1.0) * options.backoff_jitter
    return delay * (1.0 + jitter)


def capabilities_from_hello(hello: Hello, default_max_hold_s: float) -> Capabilities:
    feedback = hello.fields.get("feedback") == "1"
    try:
        max_hold = float(hello.fields.get("max_hold_s", default_max_hold_s))
    except ValueError as exc:
        raise ProtocolError(f"bad max_hold_s in the device's HELLO: {hello.fields}") from exc
    return Capabilities(floor_feedback=feedback, door_feedback=feedback, max_hold_s=max_hold)


def idle_seconds(hello: Hello) -> float:
    """The device's ``idle_s`` (infinite when absent or not a positive number)."""
    try:
        idle = float(hello.fields.get("idle_s", "inf"))
    except ValueError:
        return float("inf")
    return idle if idle > 0 else float("inf")


def hold_expiry(fields: dict[str, str]) -> float | None:
    """``expires_s`` of a ``KEEPOPEN`` acknowledgement, if valid."""
    try:
        expires = float(fields.get("expires_s", "nan"))
    except ValueError:
        return None
    return expires if expires > 0 else None


def state_changes(
    fields: dict[str, str], capabilities: Capabilities, floors: tuple[str, ...]
) -> dict[str, object]:
    """`DeviceState` fields from an ``ACK`` or ``EVENT``; unknown values read as unknown."""
    changes: dict[str, object] = {}
    if "held" in fields:
        changes["door_held"] = fields["held"] == "1"
    if capabilities.floor_feedback and "floor" in fields:
        changes["floor"] = fields["floor"] if fields["floor"] in floors else None
    if capabilities.floor_feedback and "lit" in fields:
        changes["pressed_floors"] = frozenset(f for f in fields["lit"].split(",") if f in floors)
    if capabilities.door_feedback and "door" in fields:
        door = fields["door"]
        known = door in {d.value for d in DoorState}
        changes["door"] = DoorState(door) if known else DoorState.unknown
    return changes
